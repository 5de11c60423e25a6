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

The bits depend on the machine as well as on the code: numpy computes ``log1p``, ``power`` and
the trigonometry of the light directions with SIMD routines chosen by the CPU's features, which
differ from one another in the last bit. So the file holds one set of digests per machine (the
numpy version and CPU features, :func:`machine_key`), and the test checks the set of the
machine it runs on; on a machine with none it is skipped, not failed. ``--write`` replaces
every set by this machine's (a change of results makes the others stale); ``--add-machine``
adds this machine's set to the others, and only when its frames equal those of a stored set
in everything but the floats of the lights (:data:`ROUNDED`): the same code's results, up to
the machine's rounding.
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
#: The digests a machine's SIMD rounding may change: the floats of the lights. Everything else
#: (superpixels, strata, ids, counts) is integers, the same on every machine.
ROUNDED = ("directions", "power", "solid_angle")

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


def stored_sets() -> list[dict]:
    """The stored digest sets, each ``{"machine": machine_key(), "cases": {name: frames}}``."""
    if not DIGESTS.is_file():
        return []
    return json.loads(DIGESTS.read_text())["machines"]


def stored_for(machine: dict) -> dict[str, list[dict]] | None:
    """The stored digests of ``machine`` (None: none stored)."""
    for entry in stored_sets():
        if entry["machine"] == machine:
            return entry["cases"]
    return None


def differences(cur: dict[str, list[dict]], ref: dict[str, list[dict]],
                ignore: tuple[str, ...] = ()) -> list[str]:
    """One line for each frame of ``cur`` whose digests (but ``ignore``) differ from ``ref``'s,
    and for each sequence ``ref`` lacks or holds another number of frames of."""
    bad = []
    for name, frames in cur.items():
        if name not in ref or len(ref[name]) != len(frames):
            bad.append(f"{name}: no stored digests of its {len(frames)} frames")
            continue
        for t, (a, b) in enumerate(zip(frames, ref[name], strict=True)):
            diff = sorted(k for k in a if k not in ignore and a[k] != b.get(k))
            if diff:
                bad.append(f"{name} frame {t}: {', '.join(diff)}")
    return bad


def _store(sets: list[dict]) -> None:
    """Write the digest sets (:func:`~mi_tspenv.fileio.atomic_write_bytes`: never
    half-written)."""
    from mi_tspenv.fileio import atomic_write_bytes

    DIGESTS.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(DIGESTS, (json.dumps({"machines": sets}, indent=1) + "\n").encode())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true",
                      help="store this machine's digests of the current code, dropping the others")
    mode.add_argument("--add-machine", action="store_true",
                      help="add this machine's digests to the others (its results must equal "
                           "a stored set's but for the lights' floats)")
    args = ap.parse_args(argv)
    machine = machine_key()
    cur = digests()
    sets = stored_sets()
    if args.write:
        _store([{"machine": machine, "cases": cur}])
        print(f"wrote {DIGESTS}")
        return 0
    if args.add_machine:
        others = [e for e in sets if e["machine"] != machine]
        if not others:
            print("no other machine's digests to check against: use --write")
            return 1
        if not any(not differences(cur, e["cases"], ROUNDED) for e in others):
            print("refused: this machine's results differ from every stored set beyond "
                  f"the lights' floats ({', '.join(ROUNDED)})")
            for line in differences(cur, others[0]["cases"], ROUNDED):
                print(line)
            return 1
        _store([*others, {"machine": machine, "cases": cur}])
        print(f"added this machine's digests to {DIGESTS} ({len(others) + 1} machines)")
        return 0
    ref = stored_for(machine)
    if ref is None:
        print(f"note: no digests of this machine ({machine}); comparing with another's, "
              "whose lights' floats may differ in the last bit")
        ref = sets[0]["cases"]
    bad = differences(cur, ref)
    for line in bad:
        print(line)
    print("identical" if not bad else f"{len(bad)} frame(s) differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
