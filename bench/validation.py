"""The cost of validation per sample: size check, decode-time limits, checks and sources, against plain decoding.

Run by hand: ``.venv/bin/python bench/validation.py [--samples 200000] [--runs 5]``; ``--quick`` runs the
same paths at tiny sizes. ``bench/context.py`` and ``bench/history.py`` import :func:`cost_per_sample` and
print it beside their ingest rates.

* ``decode only``: each JSON pose decoded as the receivers did before validation (``codec.decode`` and the
  check that it names the object of its key);
* ``validated``: the same through an :class:`~roomsense.protocol.validation.Admission` (size, decode with the
  protocol's limits, id, seq, time, HLC time, bounds, the source bound to the object);
* the difference is what validation costs per sample. Poses of 200 objects, each object's live token known
  and its samples from one session, as in a room; medians of ``--runs``.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from dataclasses import dataclass
from typing import Any

from roomsense.agents.runtime import decode_object_message
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment, parse_deployment
from roomsense.protocol.messages import Pose
from roomsense.protocol.validation import Admission

SOURCE = "0a1b2c3d4e5f60718293a4b5c6d7e8f9"


@dataclass(frozen=True)
class Sample:
    object_id: str
    payload: bytes
    hlc: str


def hall_deployment(hall_cm: float = 4000.0) -> Deployment:
    """A hall of ad-hoc objects whose one zone spans it: bounds 0..hall_cm plus the margin."""
    return parse_deployment(
        f'site = "bench"\nroom = "hall"\n[validation]\nad_hoc_objects = true\n'
        f'[[zones]]\nid = "hall"\npolygon = [[0.0, 0.0], [{hall_cm}, 0.0], [{hall_cm}, {hall_cm}], [0.0, {hall_cm}]]\n'
    )


def hlc_at(t: float, source: str = SOURCE) -> str:
    seconds = int(t)
    return f"{(seconds << 32) | int((t - seconds) * 2**32)}/{source}"


def pose_samples(objects: int, count: int, hall_cm: float = 4000.0, seed: int = 2) -> list[Sample]:
    rng = random.Random(seed)
    now = time.time()
    base = int(now * 1000) - count
    samples = []
    for n in range(count):
        i = n % objects
        t = now - 1.0 + n * 1e-6
        pose = Pose(
            object=f"o{i}",
            seq=base + n // objects,
            time=t,
            x=rng.uniform(0, hall_cm),
            y=rng.uniform(0, hall_cm),
            heading=rng.uniform(0, 360),
            sigma_xy=3.0,
            sigma_heading=2.0,
            readers=("R1", "R2", "R3", "R4"),
            estimator="rigid",
            hlc=hlc_at(t),
        )
        samples.append(Sample(pose.object, codec.encode(pose), pose.hlc))
    return samples


def _decode_only(samples: list[Sample], kind: Any) -> float:
    started = time.perf_counter()
    for sample in samples:
        decode_object_message(sample.payload, kind, "json", sample.object_id, "pose")
    return time.perf_counter() - started


def _validated(samples: list[Sample], kind: Any, admission: Admission) -> float:
    admit = admission.live_pose
    now = time.time()
    started = time.perf_counter()
    for sample in samples:
        if admit(sample.object_id, sample.payload, kind, "json", sample.hlc, now) is None:
            raise AssertionError(f"{sample.object_id}'s pose was held: its token should be known")
    return time.perf_counter() - started


def cost_per_sample(
    deployment: Deployment, samples: list[Sample], kind: Any = Pose, runs: int = 5
) -> tuple[float, float]:
    """Microseconds per sample: (decoded only, validated); medians of ``runs`` alternating rounds."""
    admission = Admission(deployment)
    now = time.time()
    for object_id in {s.object_id for s in samples}:
        admission.token("object", object_id, True, now)
    plain, checked = [], []
    for _ in range(runs):
        plain.append(_decode_only(samples, kind))
        checked.append(_validated(samples, kind, admission))
    per = 1e6 / len(samples)
    return statistics.median(plain) * per, statistics.median(checked) * per


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=200_000)
    parser.add_argument("--objects", type=int, default=200)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="the same paths at tiny sizes")
    args = parser.parse_args()
    if args.quick:
        args.samples, args.runs = 5_000, 1
    deployment = hall_deployment()
    samples = pose_samples(args.objects, args.samples)
    plain, checked = cost_per_sample(deployment, samples, Pose, args.runs)
    print(f"{args.samples:,} JSON poses of {args.objects} objects, medians of {args.runs} alternating rounds")
    print(f"decode only (as before validation):  {plain:6.2f} µs per pose")
    print(f"validated (admission):               {checked:6.2f} µs per pose")
    print(f"validation's own cost:               {checked - plain:6.2f} µs per pose")
    return 0


if __name__ == "__main__":
    sys.exit(main())
