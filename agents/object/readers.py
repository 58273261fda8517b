"""An object's readers, opened by spec through the runtime's device registry into a :class:`~.pool.ReaderPool`.

Every reader is opened the same way, whatever its driver: ``open_device("reader", spec, context)``
with a :class:`~roomsense.agents.runtime.devices.DeviceContext` naming the reader, the deployment,
the object (``owner``), the reader's own entry (``config``), the tag map and the carpet, and one
:class:`~roomsense.agents.runtime.devices.DeviceScope` for all of the object's readers (simulated
readers share one simulated object through it). A reader whose port cannot be opened yet starts
down: the pool keeps reopening it.
"""

from __future__ import annotations

from collections.abc import Mapping

from roomsense.agents.runtime import read_tag_map
from roomsense.agents.runtime.devices import DeviceContext, DeviceScope, ReaderDisconnected, open_device
from roomsense.protocol.deployment import Deployment, ObjectAgentConfig, ObjectConfig

from .errors import ObjectAgentError
from .pool import Reader, ReaderPool


def reader_specs(obj: ObjectConfig, overrides: Mapping[str, str]) -> dict[str, str]:
    """Reader id → spec for each of the object's readers, ``overrides`` replacing the deployment's."""
    known = {reader.id for reader in obj.readers}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ObjectAgentError(
            f"object {obj.id!r} has no reader {', '.join(unknown)} (its readers: {', '.join(sorted(known))})"
        )
    return {reader.id: overrides.get(reader.id, reader.spec) for reader in obj.readers}


def open_readers(
    deployment: Deployment,
    obj: ObjectConfig,
    overrides: Mapping[str, str] | None = None,
    *,
    settings: ObjectAgentConfig | None = None,
) -> ReaderPool:
    """Open every reader of ``obj`` (specs from the deployment, ``overrides`` by reader id) into one pool.

    A bad spec is a :class:`~roomsense.agents.runtime.devices.ReaderSpecError` (nothing stays open).
    """
    settings = deployment.agent if settings is None else settings
    specs = reader_specs(obj, overrides or {})
    tag_map = read_tag_map(deployment) or None
    scope = DeviceScope()
    opened: list[tuple[str, Reader]] = []
    down: dict[str, str] = {}
    try:
        for config in obj.readers:
            spec = specs[config.id]
            context = DeviceContext(
                name=config.id,
                deployment=deployment,
                owner=obj,
                config=config,
                tag_map=tag_map,
                carpet=obj.carpet,
                scope=scope,
            )
            try:
                driver = open_device("reader", spec, context)
            except ReaderDisconnected as exc:
                driver = open_device("reader", spec, context, lazy=True)
                down[config.id] = str(exc)
            opened.append((config.id, driver))
        return ReaderPool(
            opened,
            reopen_min_s=settings.reopen_min_s,
            reopen_max_s=settings.reopen_max_s,
            down=down,
            specs=specs,
            scope=scope,
        )
    except BaseException:
        for _reader_id, driver in opened:
            driver.close()
        scope.close()
        raise
