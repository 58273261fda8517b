"""Every sample validated before it counts, in one place: the context agent, the history store and the KQML bridge.

API (pure: the caller passes its clock ``now`` in Unix seconds and serialises access)::

    from roomsense.protocol.validation import Admission, SampleRefused, reasons

    admission = Admission(deployment, *, hold_s=3.0, linger_s=5.0, rebind_after_s=10.0, max_held=20_000)

    # liveliness: every change of agents/object/<id> and agents/terminal/<id> (and the tokens a get found)
    admission.token(kind, object_id, alive, now) -> Released
        # .accepted: [(message, item)] held until now, counting now; .refused: [(key, SampleRefused)]

    # live samples: True / the pose = counts now; False / None = held; a refusal raises SampleRefused
    admission.live_pose(object_id, payload, kind, fmt, hlc, now, key=, item=) -> pose | None
    admission.pose(object_id, pose, hlc, now, key=, item=) -> bool       # an already decoded pose
    admission.event(object_id, event, hlc, now, key=, item=) -> bool     # an object event
    admission.stream_event(event, hlc, now) -> None                      # context and floor events
    admission.validator.decode(payload, kind, fmt, object_id=, noun=)    # size + decode-time limits
    admission.expire(now) -> [(key, SampleRefused)]                      # held too long: no live agent

    # replayed messages (a backfill, a rebuild): checked, old is fine, from the session that published them
    admission.replayed(object_id, message, now, replier=zid) -> None

    admission.sources.bind(object_id, zid, now) | .source_of(object_id) | .alive(object_id) | .take_notices()
    admission.stats() -> {"held": n, "conflicts": {object: {"source", "others", "rebound"}}}

    SampleRefused(reason, message)   # a ProtocolError; .reason is one of reasons.REASONS
    stamp_of(hlc) -> (unix seconds, zenoh id) | None                   # "<ntp64>/<zenoh id>"
    source_id(replier) -> zenoh id   # from str(reply.replier_id) or str(reply.replier_id.zid)

``hlc`` is the sample's Zenoh timestamp as text (``Item.hlc``); ``replier`` the Zenoh id of the
session that answered a query (``reply.replier_id``). What is checked, and why, is in
:mod:`.samples` (fields, time, sequence numbers, bounds, ids) and :mod:`.sources` (who speaks
for an object); :mod:`.admission` holds samples whose token is not known yet; the reasons are
named in :mod:`.reasons`; the room's extent is :mod:`.bounds`. docs/protocol.md describes it
for users.
"""

from . import reasons
from .admission import Admission, Held, Released, source_id
from .bounds import RoomBounds
from .reasons import REASONS, SampleRefused, reason_of_decode_error
from .samples import SampleValidator, stamp_of
from .sources import SourceRegistry

__all__ = [
    "REASONS",
    "Admission",
    "Held",
    "Released",
    "RoomBounds",
    "SampleRefused",
    "SampleValidator",
    "SourceRegistry",
    "reason_of_decode_error",
    "reasons",
    "source_id",
    "stamp_of",
]
