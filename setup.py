"""Map the three code folders onto the ``roomsense`` namespace.

``agents/``, ``protocol/`` and ``kqml/`` install as ``roomsense.agents``,
``roomsense.protocol`` and ``roomsense.kqml``; nothing installs a top-level
``kqml`` (pykqml's import name) or ``agents``/``protocol``.
"""

from setuptools import find_packages, setup

ROOTS = {"roomsense.agents": "agents", "roomsense.protocol": "protocol", "roomsense.kqml": "kqml"}

packages: list[str] = []
package_dir: dict[str, str] = {}
for name, folder in ROOTS.items():
    package_dir[name] = folder
    packages.append(name)
    packages += [f"{name}.{sub}" for sub in find_packages(folder)]

setup(packages=packages, package_dir=package_dir)
