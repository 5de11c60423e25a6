"""Digests of ``tsp`` results on fixed sequences, the reference that speed work must keep.

Every frame of a few fixed sequences is sampled with ``tsp`` (default parameters, and three
settings whose code paths the defaults skip) and reduced to SHA-256 digests of its
superpixels, strata, ids and lights, plus the counts. The digests of the code as it was before
the speed work (the three settings': as of Dec 24, b006acb) are stored in
``tests/data/tsp_digests.json``;
``tests/test_speed_equivalence.py`` checks that the current code gives the same bits.

Regenerate (only when a change of results is intended and measured, and say so in the commit
message)::

    python tests/tsp_reference.py --write

Without ``--write`` it prints the frames whose digests differ from the stored ones.

The bits depend on the machine as well as on the code: numpy computes ``log1p`` and ``power``
with SIMD routines chosen by the CPU's features (AVX-512 here), which differ from the scalar
ones in the last bit. The file records the numpy version and CPU features it was made with
(``_machine``); on another machine the equivalence test is skipped, not failed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import mi_tspenv

DIGESTS = Path(__file__).resolve().parent / "data" / "tsp_digests.json"

#: name -> (spec, (W, H), frames, tsp parameters): the fixed sequences. ``flame_512`` keeps
#: the flow at full detail (``flow_rows=None``, the only setting before it existed), so its
#: digests still check the code before the speed work; ``flame_512_rows64`` has the flow's
#: level of 64 rows (the default until Dec 23, 32 since). Both sample at the frames' own
#: resolution (``work_rows=None``, the only setting before it existed); ``flame_512_work128``
#: has the defaults (sampled at 256x128, strata brought back to 512x256). The last three
#: pin paths the defaults never take: ``stable_recut`` (the previous cut kept), the paper's
#: preset (Eq. 8 on the whole set, no tracked parts, the literal split and merge means) and
#: ``max_lights`` (the cap's merges, of split parts too).
CASES = {
    "flame_256": ("flame", (256, 128), 12, {}),
    "room_256": ("room", (256, 128), 12, {}),
    "sunsky_128": ("sunsky", (128, 64), 12, {}),
    "flame_512": ("flame", (512, 256), 4, {"flow_rows": None, "work_rows": None}),
    "flame_512_rows64": ("flame", (512, 256), 4, {"work_rows": None, "flow_rows": 64}),
    "flame_512_work128": ("flame", (512, 256), 4, {}),
    # a captured map's path (read, resampled, turned 1.3 pixels a frame) on a generated map of
    # the same character (the museum's stand-in of tests/synthetic.py), so every clone checks it
    "stand_in_256": ("stand-in:museum.exr", (256, 128), 8, {}),
    "flame_128_stable_recut": ("flame", (128, 64), 10, {"stable_recut": True}),
    "sunsky_128_paper": ("sunsky", (128, 64), 10, {"preset": "paper"}),
    "room_128_cap": ("room", (128, 64), 10, {"max_lights": 25}),
}


def frames_of(name: str) -> list[np.ndarray]:
    """The frames of a fixed sequence."""
    spec, res, n, _ = CASES[name]
    if spec.startswith("stand-in:"):
        from synthetic import stand_in

        from mi_tspenv.sequence import resample

        base = resample(stand_in(spec.split(":", 1)[1]), res)
        # turned about the vertical axis by 1.3 pixels a frame (linear interpolation)
        out = []
        for t in range(n):
            shift = 1.3 * t
            i = int(np.floor(shift))
            f = shift - i
            a, b = np.roll(base, -i, axis=1), np.roll(base, -i - 1, axis=1)
            out.append(((1 - f) * a + f * b).astype(np.float32))
        return out
    seq = mi_tspenv.load_sequence(spec, resolution=res, n_frames=n)
    return [seq[i] for i in range(n)]


def machine_key() -> dict:
    """The numpy version and SIMD features the digests depend on."""
    from numpy._core._multiarray_umath import __cpu_features__

    feats = ",".join(sorted(k for k, v in __cpu_features__.items() if v))
    return {"numpy": np.__version__, "simd": hashlib.sha256(feats.encode()).hexdigest()[:16]}


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def frame_digest(sampler: mi_tspenv.OnlineSampler, frame: np.ndarray) -> dict:
    """Step the sampler on one frame and digest everything it produced."""
    res = sampler.step(frame)
    impl = sampler._impl
    sp, st = impl.last_superpixels, impl.last_strata
    return {
        "n_superpixels": int(sp.ids.size),
        "n_strata": len(res.lights),
        "births": int(sp.births),
        "deaths": int(sp.deaths),
        "superpixels": _sha(sp.labels.astype(np.int32)) + _sha(sp.ids.astype(np.int64)),
        "strata": _sha(res.labels.astype(np.int32)),
        "mapped": _sha(st.mapped_labels.astype(np.int32)),
        "ids": _sha(res.lights.ids),
        "directions": _sha(res.lights.directions),
        "power": _sha(res.lights.power),
        "solid_angle": _sha(res.lights.solid_angle),
    }


def digests(names=None) -> dict[str, list[dict]]:
    """Digests of every frame of the named fixed sequences (all by default)."""
    out = {}
    for name in names or CASES:
        frames = frames_of(name)
        sampler = mi_tspenv.OnlineSampler("tsp", **CASES[name][3])
        out[name] = [frame_digest(sampler, f) for f in frames]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="store the digests of the current code")
    args = ap.parse_args(argv)
    cur = digests()
    if args.write:
        DIGESTS.parent.mkdir(parents=True, exist_ok=True)
        DIGESTS.write_text(json.dumps({"_machine": machine_key(), **cur}, indent=1)
                           + "\n")
        print(f"wrote {DIGESTS}")
        return 0
    ref = json.loads(DIGESTS.read_text())
    if ref.get("_machine") != machine_key():
        print(f"note: digests made on another machine ({ref.get('_machine')})")
    bad = 0
    for name, frames in cur.items():
        if name not in ref:
            bad += 1
            print(f"{name}: no stored digests")
            continue
        for t, (a, b) in enumerate(zip(frames, ref.get(name, []), strict=False)):
            diff = sorted(k for k in a if a[k] != b.get(k))
            if diff:
                bad += 1
                print(f"{name} frame {t}: {', '.join(diff)}")
    print("identical" if not bad else f"{bad} frame(s) differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
