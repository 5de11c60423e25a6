"""The coherence study (issue 10, part 3): does ``tsp`` flicker least, on a fair comparison?

For every case (a sequence on a scene: every scene of the full study, its three sequences on
two scenes each, the real maps of ``../shared/data`` turning 0.5 and 2 degrees a frame when
present, and the stress sequences ``sun`` and ``switch``) it

1. samples the frames with ``tsp`` (its own count ``N_t``), with the paper's variant
   (``tsp-paper``, :func:`paper_params`), with the ``tsp`` variants of :data:`TSP_VARIANTS`
   (reported outside the targets) and with every baseline in both budget modes
   (:func:`mi_tspenv.studies.experiment.mode_budgets`): ``frame``, ``tsp``'s count of each frame
   (the paper's protocol), and ``constant``, its mean over the sequence;
2. renders every light set with ``manylights`` (``light_set_only``: every light, one shadow ray
   each, no BSDF sampling) through the centres of a 4 x 4 grid in each pixel, the pixel their
   mean (:data:`DEFAULT_SUBPIXELS`; ``subpixels=1``: through pixel centres, the protocol of
   every measurement quoted in this package's docstrings before Dec 25, main 7ab88f7 and
   earlier), as point lights (deterministic) or, with
   ``light_extent="texel"``, as lights of one texel's extent (each light one of its four pixel
   centres per sample, by default the one of a pixel class with its weight as a factor,
   ``tap_choice="class"``: :mod:`~mi_tspenv.render.integrator`, :data:`DEFAULT_TAP_CHOICE`),
   every method at the same ``spp`` and with the same sample numbers, and the two references:
   Mitsuba's ``envmap`` with ``direct`` at ``ref_spp`` samples through each point (one seed for
   every frame) and one light per environment pixel;
3. reports, per case, reference and run, the mean RMSE, E(t) (Eq. 9) and E(t) normalised by the
   reference's mean luminance, with the share of E(t) held by its 2 % most flickering pixels
   (:func:`hot_share`), and checks the targets (:func:`check_targets`): ``tsp``'s E(t) at
   most the lower of q2-tree's and STS's, each in its better budget mode, and ``tsp``'s RMSE at
   most every baseline's in either mode.

Images stay in memory (nothing is written but the results), so the study is small enough for a
2-core machine (per case, measured on Dec 23 under load: sampling 4-6 s of CPU time, the
references and the light sets as point lights at 1 spp 37-46 s; the light sets alone as
texel lights 11-13 s at 1 spp, 61-100 s at 16 spp).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..lights import check_light_extent, check_tap_choice
from ..methods import LIGHTSET_KINDS, METHODS
from .error_bands import band_table

#: Where the shared real maps live, relative to a checkout.
DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
#: The baselines of the comparison (each run in both budget modes).
BASELINES = tuple(m.name for m in METHODS.values()
                  if m.kind in LIGHTSET_KINDS and not m.self_sized)
#: The temporally coherent baselines whose E(t) ``tsp`` must beat (the paper's sequence
#: methods: q2-tree and STS).
COHERENT = tuple(m.name for m in METHODS.values() if m.sequence)
#: References: Mitsuba's continuous ``envmap`` and one light per environment pixel.
REFERENCES = ("envmap", "pixels")
#: Metrics of the study (lower is better).
METRICS = ("rmse", "E", "E_norm")
#: The temporal metrics of the E(t) target.
E_METRICS = ("E", "E_norm")
#: STS settings reported beside the default, outside the targets: the setting before it was
#: tuned (:mod:`mi_tspenv.baselines.sts`).
STS_BEFORE = {"sts-energy-0.05": {"change": "energy", "temporal_threshold": 0.05}}
#: ``tsp`` variants reported beside the default, outside the targets: name -> parameters.
#: ``tsp-no-contrast``: without ``hysteresis_contrast``, the remedy behind the rise of the
#: rendered ``room`` E(t) (see :data:`ROOM_NOTE`).
TSP_VARIANTS = {"tsp-no-contrast": {"hysteresis_contrast": None}}
#: The run name of the exact light set (one light per pixel) scored against ``envmap``.
EXACT_RUN = "pixels"
#: Fraction of the pixels whose share of E(t) :func:`hot_share` reports.
HOT_FRACTION = 0.02
#: The sweep behind the tuning (``--sts-sweep``).
STS_SWEEP = {**STS_BEFORE, **{f"sts-shape-{tau:g}": {"change": "shape", "temporal_threshold": tau}
                              for tau in (0.05, 0.2, 0.4)}}
#: Columns of ``coherence.csv`` and ``coherence_frames.csv``.
COLUMNS = ("case", "reference", "run", "method", "mode", "variant", "frames", "lights", "rmse",
           "E", "E_norm", "E_hot", "sts_cell_frames")
FRAME_COLUMNS = ("case", "reference", "run", "frame", "lights", "rmse", "E", "E_norm")

#: The default light extent and samples per pixel of the light-set renders: texel lights at
#: 16 spp for every method. Measured on Dec 23 (main a29aec6 with this option) by
#: ``python scripts/coherence_study.py --cases room-reading_room,sunsky-spheres,museum-0.5deg,
#: museum-2deg,hall-0.5deg,hall-2deg --light-extent point --spp 1`` and the same with
#: ``--light-extent texel --spp 16`` (and ``--spp 1``, ``4``): against one light per pixel,
#: in that order of cases, tsp's E(t) falls on every case from point lights to texel lights
#: at 16 spp (0.0107 -> 0.0058, 0.0098 -> 0.0082, 0.00060 -> 0.00047, 0.00150 -> 0.00107,
#: 0.00116 -> 0.00090, 0.00383 -> 0.00263) and so does its RMSE (0.055 -> 0.036,
#: 0.033 -> 0.028, 0.0150 -> 0.0105, 0.0111 -> 0.0087, 0.0232 -> 0.0174, 0.0264 -> 0.0195),
#: while the baselines at pixel centres render the same (hsw's lights are not at pixel
#: centres and change a little); the targets met (both references) go from 6 of 36 to 22 of
#: 36 (E(t) 0 -> 6 of 12). At 1 spp texel lights dither between their taps and E(t) rises on
#: every case (5 of 36 met), at 4 spp 13 of 36: the extent pays with a few samples per pixel,
#: hence 16. The other three default cases (``flame-grace_flame``, ``sun-spheres``,
#: ``switch-spheres``, on main b6ca4fb): E(t) 0.00137 -> 0.00071 (q2-tree 0.00114),
#: 0.00082 -> 0.00075, 0.00600 -> 0.00492; over all nine, 18 -> 40 targets met of 54 (E(t)
#: 4 -> 12 of 18, RMSE 10 -> 16 of 18). At 64 spp ``hall`` meets E(t) too (0.5 degree
#: 0.00082 / 0.00085, 2 degrees 0.00260 / 0.00261) and ``room`` falls to 0.00550, at about
#: 4 times the render time. Point lights draw no numbers: their images are the same at every
#: spp.
DEFAULT_LIGHT_EXTENT = "texel"
DEFAULT_SPP = 16
#: How the study's ``texel`` lights pick their tap (``manylights``' ``tap_choice``): ``class``,
#: the tap of one of four pixel classes with ``4 w`` as a factor. Through pixel centres (every
#: sample of a pixel at one shading point) with ``multijitter``'s stratified numbers at a
#: multiple of 4 spp every class gets a quarter of a pixel's samples, so a light renders as
#: the exact bilinear blend of its four taps, and its image changes continuously as it moves;
#: with ``weight`` (tap ``k`` with probability ``w_k``) a pixel's value moves in steps of
#: ``1 / spp`` of the taps' contrast, one each time a cumulative weight crosses one of its
#: numbers, which is what lights moving less than ``1 / spp`` pixel a frame flicker with.
#: Measured on Dec 24 (main 4bb8faa, same run window) by ``python scripts/coherence_study.py
#: --data ../shared/data --cases hall-0.5deg,hall-2deg,museum-0.5deg,museum-2deg,
#: flame-grace_flame,room-reading_room`` with ``--tap-choice weight`` (then the only choice)
#: and ``class``: tsp's E(t) against one light per pixel, ``hall.hdr`` 0.5 degree
#: 0.000903 -> 0.000802 (STS 0.000848), 2 degrees 0.002635 -> 0.002600 (0.002610), against
#: ``envmap`` 0.001244 -> 0.001164 (0.001204) and 0.002925 -> 0.002896 (0.002907); lower on
#: every other case too (``museum.exr`` 0.000466 -> 0.000427 and 0.001072 -> 0.001050,
#: ``flame`` 0.000705 -> 0.000682, ``room`` 0.00528 -> 0.00490); targets met on these six
#: cases 28 -> 34 of 36 (E(t) 8 -> 12 of 12; E(t) / mean on the 2-degree ``hall`` still
#: missed, 0.006848 against 0.006792 and 0.007527 against 0.00748: the blend's own, the same
#: as at 64 spp of ``weight``). tsp's RMSE rises a little on ``hall`` (0.0174 -> 0.0179,
#: 0.0195 -> 0.0196), still the lowest. Lights at pixel centres render as before; ``hsw``'s
#: (off centre) change a little. At 4 spp ``class`` gives these images too.
DEFAULT_TAP_CHOICE = "class"
#: Every image of the study is the mean of a 4 x 4 grid of points in each pixel (the pixel
#: centres of a film four times as fine, box-filtered back: ``render_centres``' ``subpixels``).
#: Through pixel centres alone the RMSE of ``sunsky-spheres`` is decided by where single lights
#: land in a dozen pixels, the glossy spheres' grazing top rims, which carry 90-96 % of a
#: frame's squared error, and the verdict flips with the film's size. Measured on Dec 25
#: (main 7ab88f7, ``--cases sunsky-spheres --res WxW``, through pixel centres): ``tsp``'s RMSE
#: against one light per pixel against the best baseline's, 48: 0.02916 / 0.02248 (missed),
#: 64: 0.02469 / 0.02633, 96: 0.02803 / 0.03782, 128: 0.03043 / 0.02736 (missed), 192:
#: 0.02591 / 0.02794. A pixel's area averages over the lights such a rim sees: at 48x48
#: (``--subpixels k``) 0.01490 / 0.02137 with a 2 x 2 grid, 0.01291 / 0.01319 with 3 x 3,
#: 0.01153 / 0.01377 with 4 x 4; against ``envmap`` 0.07154 / 0.07269, 0.06899 / 0.06880
#: (missed by 0.3 %) and 0.06793 / 0.06814, a tie. The grid costs 16 times the rays: the whole
#: study took 58 minutes here (its first 25 beside another render) instead of 8.
DEFAULT_SUBPIXELS = 4


@dataclass(frozen=True)
class Case:
    """One sequence on one scene.

    Attributes
    ----------
    name
        Its label in tables.
    spec
        What :func:`mi_tspenv.load_sequence` loads.
    scene
        A scene of ``scenes/`` (or a path).
    params
        Generator parameters (``source``, ``degrees_per_frame``, ...).
    shift
        Columns every frame is rolled by before any method or reference sees it
        (``numpy.roll`` along the longitude: the environment turned ``360 * shift / W``
        degrees about the vertical axis; :func:`shifted_cases`). 0: the frames as loaded.
    base
        The name of the case it is a draw of, at shift 0 and with the study's ``tsp`` (empty:
        ``name``).
    tsp_params
        ``tsp`` parameters of this case alone, over the study's ``tsp_params``
        (:func:`lattice_cases`: another superpixel count).
    """

    name: str
    spec: str
    scene: str
    params: dict = field(default_factory=dict)
    shift: int = 0
    base: str = ""
    tsp_params: dict = field(default_factory=dict)


#: Degrees a frame of the ``museum`` and ``hall`` turntables of the issue's cases.
TURNTABLE_DEGREES = (0.5, 2.0)


def default_cases(data: Path = DATA,
                  degrees: Sequence[float] = TURNTABLE_DEGREES) -> tuple[Case, ...]:
    """The cases of the issue: every scene of the full study
    (:data:`~mi_tspenv.studies.experiment.FULL`'s ``combos``, ``<sequence>-<scene>``), the
    turntables only where ``data`` holds the maps, one case ``<map>-<d>deg`` for each of
    ``degrees`` (other speeds: settings the issue's cases did not choose anything on), and the
    stress sequences ``sun`` and ``switch``. Until Dec 24 the study's scenes were one per
    sequence (``flame-grace_flame``, ``room-reading_room``, ``sunsky-spheres``)."""
    from .experiment import FULL

    cases = [Case(f"{seq}-{Path(scene).stem}", seq, scene) for seq, scene in FULL.combos]
    for name in ("museum.exr", "hall.hdr"):
        if (data / name).is_file():
            for deg in degrees:
                cases.append(Case(f"{Path(name).stem}-{deg:g}deg", "turntable", "spheres.xml",
                                  {"source": str(data / name), "degrees_per_frame": deg}))
    cases += [Case("sun-spheres", "sun", "spheres.xml"),
              Case("switch-spheres", "switch", "spheres.xml")]
    return tuple(cases)


def shifted_cases(cases: Sequence[Case], shifts: Sequence[int] = (0,)) -> tuple[Case, ...]:
    """Each case at each of ``shifts`` (columns; :attr:`Case.shift`), named ``<case>`` at 0 and
    ``<case>-shift+1``, ``<case>-shift-1``, ... otherwise.

    A verdict at one shift depends on where single lights land in the view of a mirror or
    glossy sphere: on ``sunsky-spheres`` a turn of one column moves tsp's RMSE against one
    light per pixel from 0.02916 to 0.03126 and STS's from 0.02248 to 0.01986. The study at a
    few shifts (its "Over the shifts" table) tells a change of a method from that lottery.
    """
    return tuple(replace(c, name=c.name if d == 0 else f"{c.name}-shift{d:+d}", shift=d,
                         base=c.base or c.name)
                 for c in cases for d in shifts)


def lattice_cases(cases: Sequence[Case], sizes: Sequence[int] = ()) -> tuple[Case, ...]:
    """Each case with ``tsp``'s ``n_superpixels`` at each of ``sizes``, named ``<case>-n<k>``
    (none: the cases as they are).

    The superpixels are seeded on a Fibonacci lattice of ``n_superpixels`` points, and which
    lattice a case gets is a lottery of its own: where the lattice's cells fall against a
    scene's sharp transport (a floor's edge seen in a glossy sphere, a lamp's highlight) moves
    ``tsp``'s RMSE and E(t) by tens of percent from one count to the next (``room``'s E(t)
    against one light per pixel over three turns: 0.00408 at the default's 300, 0.00583 at
    290; ``sunsky-spheres``' RMSE misses at 300 and is met at 280 and 320: the README). Over a
    few counts, as over a few turns (:func:`shifted_cases`), the study's table
    over the draws tells a method's verdict from the lattice it drew. The baselines follow each
    draw's ``tsp`` counts, as always.
    """
    if not sizes:
        return tuple(cases)
    return tuple(replace(c, name=f"{c.name}-n{k}", base=c.base or c.name,
                         tsp_params={**c.tsp_params, "n_superpixels": int(k)})
                 for c in cases for k in sizes)


@dataclass
class CoherenceConfig:
    """What the study renders.

    Attributes
    ----------
    cases
        The cases.
    n_frames
        Frames of each sequence.
    film
        Film ``(width, height)``.
    subpixels
        Every image of the study rendered through the centres of a ``subpixels x subpixels``
        grid of each pixel, ``spp`` (``ref_spp``) samples through each point, the pixel their
        mean (:func:`~mi_tspenv.report.pixelcentres.render_centres`; :data:`DEFAULT_SUBPIXELS`).
    env_res
        Environment ``(W, H)``.
    ref_spp
        Samples of the ``envmap`` reference through each point of a pixel (``subpixels``).
    baselines
        The baselines (each in both budget modes).
    paper
        Also run the paper's variant of ``tsp`` (:func:`paper_params`).
    sts_variants
        Other STS settings, name -> parameters, run in both budget modes and reported outside
        the targets.
    tsp_variants
        Other ``tsp`` settings, name -> parameters, run with their own counts and reported
        outside the targets.
    tsp_params
        Parameters of ``tsp`` itself (empty: its defaults), whose counts set every baseline's
        budget; e.g. ``{"n_superpixels": 280}`` to see how the verdicts depend on the seed
        lattice.
    light_extent
        ``manylights``' ``light_extent`` for every light-set run: ``point`` or ``texel``.
    spp
        Samples of every light-set run through each point of a pixel (one seed for every frame).
    tap_choice
        ``manylights``' ``tap_choice`` of ``texel`` lights (:data:`DEFAULT_TAP_CHOICE`).
    sampler
        Mitsuba sampler of their sample numbers (``texel`` draws one per light and sample;
        ``multijitter`` stratifies them over a pixel's samples). Point lights draw none: their
        images are the same at every ``spp`` and with every sampler.
    error_bands
        Bands of rows ``(a, b)`` of the map: for each, ``tsp`` and its RMSE and E(t) rivals
        against ``pixels`` are rendered again with their own lights only where they lie in rows
        ``a .. b-1`` (with their strata) and one light per pixel elsewhere
        (:mod:`.error_bands`; none: not done).
    """

    cases: tuple[Case, ...]
    n_frames: int = 24
    film: tuple[int, int] = (48, 48)
    subpixels: int = DEFAULT_SUBPIXELS
    env_res: tuple[int, int] = (128, 64)
    ref_spp: int = 1024
    baselines: tuple[str, ...] = BASELINES
    paper: bool = True
    sts_variants: dict = field(default_factory=lambda: dict(STS_BEFORE))
    tsp_variants: dict = field(default_factory=lambda: dict(TSP_VARIANTS))
    tsp_params: dict = field(default_factory=dict)
    light_extent: str = DEFAULT_LIGHT_EXTENT
    spp: int = DEFAULT_SPP
    tap_choice: str = DEFAULT_TAP_CHOICE
    sampler: str = "multijitter"
    error_bands: tuple[tuple[int, int], ...] = ()


def _log(msg: str) -> None:
    import sys

    print(f"[coherence {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def paper_params() -> dict:
    """The parameters of ``tsp`` as the paper has it: ``preset="paper"`` where the sampler has
    that preset, else the switches it stands for (no tracked split parts, the literal split
    mean, the plain k-center and, where the sampler has it, Eq. 8 on the whole mapped set)."""
    from dataclasses import fields

    from ..methods import OnlineSampler
    from ..tsp.strata import StrataParams

    try:
        OnlineSampler("tsp", preset="paper")
        return {"preset": "paper"}
    except (TypeError, ValueError):
        pass
    params = {"track_splits": False, "steady_split": False, "weighted_split": False}
    if "eq8_whole_set" in {f.name for f in fields(StrataParams)}:
        params["eq8_whole_set"] = True
    return params


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


def load_case_frames(case: Case, n_frames: int, env_res: tuple[int, int]) -> list[np.ndarray]:
    """The cleaned frames of a case, each rolled by its :attr:`Case.shift` columns."""
    from ..generators import GENERATORS
    from ..sequence import load_sequence

    extra = {"n_frames": n_frames, **case.params} if case.spec in GENERATORS else {}
    seq = load_sequence(case.spec, tuple(env_res), **extra)
    n = min(len(seq), n_frames)
    return [np.roll(seq[t], case.shift, axis=1) if case.shift else np.array(seq[t])
            for t in range(n)]


def sample_case(frames: Sequence[np.ndarray], baselines: Sequence[str] = BASELINES,
                paper: bool = True, sts_variants: dict | None = None,
                tsp_variants: dict | None = None,
                tsp_params: dict | None = None) -> dict[str, dict]:
    """Every light-set run of one case: run name -> ``{"method", "mode", "variant",
    "results"}``.

    ``tsp`` (with ``tsp_params``) and ``tsp-paper`` choose their own counts (mode ``own``), and
    so does each of
    ``tsp_variants`` (name -> ``tsp`` parameters, run ``<name>`` with ``variant`` True); each
    baseline is run as ``<method>-frame`` and ``<method>-constant``
    (:func:`~.experiment.mode_budgets` at ``k = 1`` of ``tsp``'s counts), and each of
    ``sts_variants`` (name -> STS parameters) as ``<name>-frame`` and ``<name>-constant`` with
    ``variant`` True.
    """
    from ..methods import sample_sequence
    from .experiment import BUDGET_MODES, mode_budgets

    frames = list(frames)
    base = sample_sequence(frames, "tsp", **(tsp_params or {}))
    runs = {"tsp": {"method": "tsp", "mode": "own", "variant": False, "results": base}}
    if paper:
        runs["tsp-paper"] = {"method": "tsp-paper", "mode": "own", "variant": False,
                             "results": sample_sequence(frames, "tsp", **paper_params())}
    for name, params in (tsp_variants or {}).items():
        runs[name] = {"method": name, "mode": "own", "variant": True,
                      "results": sample_sequence(frames, "tsp", **params)}
    counts = [max(1, len(r.lights)) for r in base]
    todo = [(m, m, {}, False) for m in baselines]
    todo += [(name, "sts", p, True) for name, p in (sts_variants or {}).items()]
    for name, m, params, variant in todo:
        for mode in BUDGET_MODES:
            res = sample_sequence(frames, m, n_lights=mode_budgets(counts, 1.0, mode), **params)
            runs[f"{name}-{mode}"] = {"method": name, "mode": mode, "variant": variant,
                                      "results": res}
    return runs


def cell_frames(results: Sequence) -> float | None:
    """STS: the mean, over frames, of the mean number of frames its cells span
    (``stats["mean_cell_frames"]``); None for other methods."""
    v = [r.stats["mean_cell_frames"] for r in results if "mean_cell_frames" in r.stats]
    return float(np.mean(v)) if v else None


# --------------------------------------------------------------------------------------------
# Rendering and metrics
# --------------------------------------------------------------------------------------------




def light_kind(light_extent: str, tap_choice: str = "class") -> str:
    """The :data:`~mi_tspenv.studies.experiment.KINDS` scene of a light extent (and, for
    ``texel`` lights, of a tap choice).

    Raises
    ------
    ValueError
        For an extent not in :data:`~mi_tspenv.lights.LIGHT_EXTENTS` or a tap choice not in
        :data:`~mi_tspenv.lights.TAP_CHOICES`.
    """
    if check_light_extent(light_extent) == "point":
        return "lights"
    return "texel" if check_tap_choice(tap_choice) == "class" else "texel-weight"


def render_case(case: Case, frames: Sequence[np.ndarray], runs: dict[str, dict],
                cfg: CoherenceConfig, log: Callable[[str], None] = _log,
                references: bool = True
                ) -> tuple[dict[str, list[np.ndarray]], dict[str, list[np.ndarray]]]:
    """The renders of every run and (unless ``references`` is False: none) the two
    references: ``(images, references)``."""
    from .experiment import StudyConfig, StudyScenes, pixel_lights, scene_path

    n = len(frames)
    # the emitter is loaded with a built-in sequence and then handed the case's frames
    scfg = StudyConfig(name="coherence", combos=(), n_frames=n, film=tuple(cfg.film),
                       subpixels=cfg.subpixels,
                       env_res=tuple(cfg.env_res))
    images: dict[str, list[np.ndarray]] = {}
    refs: dict[str, list[np.ndarray]] = {}
    scenes = StudyScenes(scene_path(case.scene), "flame", scfg)
    kind = light_kind(cfg.light_extent, cfg.tap_choice)
    try:
        for name, run in runs.items():
            t0 = time.perf_counter()
            images[name] = [scenes.render(kind, t, frames[t], run["results"][t], cfg.spp, 0,
                                          cfg.sampler)[0] for t in range(n)]
            log(f"{case.name}: {name} ({time.perf_counter() - t0:.1f} s)")
        if not references:
            return images, refs
        refs["pixels"] = [scenes.render("lights", t, frames[t], pixel_lights(frames[t]))[0]
                          for t in range(n)]
        t0 = time.perf_counter()
        refs["envmap"] = [scenes.render("envmap", t, frames[t], None, cfg.ref_spp, 1001,
                                        "multijitter")[0] for t in range(n)]
        log(f"{case.name}: references ({time.perf_counter() - t0:.1f} s)")
    finally:
        scenes.close()
    return images, refs


def frame_metrics(images: Sequence[np.ndarray], refs: Sequence[np.ndarray]) -> dict:
    """Per frame: RMSE (every frame), E(t) and normalised E(t) (NaN on frame 0)."""
    from ..metrics import rmse, temporal_inconsistency

    n = len(images)
    nan = np.array([math.nan])
    e = temporal_inconsistency(images, refs) if n > 1 else np.zeros(0)
    en = temporal_inconsistency(images, refs, normalise=True) if n > 1 else np.zeros(0)
    return {"rmse": np.array([rmse(a, b) for a, b in zip(images, refs, strict=True)]),
            "E": np.concatenate([nan, e]), "E_norm": np.concatenate([nan, en])}


def hot_share(images: Sequence[np.ndarray], refs: Sequence[np.ndarray],
              fraction: float = HOT_FRACTION) -> float | None:
    """The share of a run's E(t) (Eq. 9 summed over frames ``1 .. T-1``) held by the
    ``fraction`` of its pixels with the most: near ``fraction`` when the flicker is spread
    evenly, near 1 when a few pixels (a highlight) hold it. None for fewer than two frames or
    no flicker at all."""
    from ..sphere import luminance

    if len(images) < 2:
        return None
    x = np.stack([luminance(np.asarray(a, dtype=np.float64)) for a in images])
    xr = np.stack([luminance(np.asarray(b, dtype=np.float64)) for b in refs])
    e = ((np.abs(x[1:] - xr[1:]) + 1.0) * np.abs(np.diff(x, axis=0) - np.diff(xr, axis=0)))
    per_pixel = np.sort(e.sum(axis=0).ravel())[::-1]
    total = float(per_pixel.sum())
    if not total > 0:
        return None
    k = max(1, math.ceil(fraction * per_pixel.size))
    return float(per_pixel[:k].sum() / total)


def _mean(v) -> float | None:
    a = np.asarray(v, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def case_rows(case: Case, runs: dict[str, dict], images: dict[str, list[np.ndarray]],
              refs: dict[str, list[np.ndarray]], exact_lights: int | None = None
              ) -> tuple[list[dict], list[dict]]:
    """Summary rows (one per reference and run) and per-frame rows of one case.

    Besides the runs, the exact light set (the ``pixels`` reference, ``exact_lights`` lights)
    is scored against ``envmap`` as the run :data:`EXACT_RUN`, outside the targets: the RMSE and
    E(t) against ``envmap`` that every light-set method tends to as its count grows, so a
    target below it cannot be met by any light set rendered this way.
    """
    rows, frame_rows = [], []
    for ref in REFERENCES:
        for name, run in runs.items():
            fm = frame_metrics(images[name], refs[ref])
            counts = [len(r.lights) for r in run["results"]]
            rows.append({"case": case.name, "reference": ref, "run": name,
                         "method": run["method"], "mode": run["mode"],
                         "variant": bool(run.get("variant")), "frames": len(counts),
                         "lights": float(np.mean(counts)),
                         **{m: _mean(fm[m]) for m in METRICS},
                         "E_hot": hot_share(images[name], refs[ref]),
                         "sts_cell_frames": cell_frames(run["results"])})
            for t, c in enumerate(counts):
                frame_rows.append({"case": case.name, "reference": ref, "run": name,
                                   "frame": t, "lights": c,
                                   **{m: float(fm[m][t]) for m in METRICS}})
    fm = frame_metrics(refs["pixels"], refs["envmap"])
    lights = None if exact_lights is None else float(exact_lights)
    rows.append({"case": case.name, "reference": "envmap", "run": EXACT_RUN,
                 "method": EXACT_RUN, "mode": "exact", "variant": True,
                 "frames": len(refs["pixels"]), "lights": lights,
                 **{m: _mean(fm[m]) for m in METRICS},
                 "E_hot": hot_share(refs["pixels"], refs["envmap"]), "sts_cell_frames": None})
    for t in range(len(refs["pixels"])):
        frame_rows.append({"case": case.name, "reference": "envmap", "run": EXACT_RUN,
                           "frame": t, "lights": lights,
                           **{m: float(fm[m][t]) for m in METRICS}})
    return rows, frame_rows


# --------------------------------------------------------------------------------------------
# Targets (pure functions of the summary rows)
# --------------------------------------------------------------------------------------------


def best_mode(rows: Sequence[dict], method: str, metric: str) -> tuple[str, float] | None:
    """A baseline's better budget mode for ``metric`` (lower is better) among ``rows`` (one
    case and reference): ``(mode, value)``, or None when it has no value."""
    cand = [(r[metric], r["mode"]) for r in rows
            if r["method"] == method and r.get(metric) is not None
            and math.isfinite(r[metric])]
    if not cand:
        return None
    value, mode = min(cand)
    return mode, value


def check_targets(rows: Sequence[dict], subject: str = "tsp") -> list[dict]:
    """The targets of one case and reference, for the run ``subject``.

    For each E metric of :data:`E_METRICS`: ``subject``'s value at most the lowest of the
    :data:`COHERENT` baselines, each in its better budget mode. For RMSE: at most the lowest of
    every baseline (runs whose method is not a ``tsp`` variant) in either mode. Rows marked
    ``variant`` (other STS settings) are left out.

    Returns
    -------
    list of dict
        ``{"metric", "tsp", "rival", "rival_mode", "rival_value", "met", "ratio"}`` per target
        (``ratio``: subject / rival; ``met`` None when a value is missing).
    """
    me = next((r for r in rows if r["run"] == subject), None)
    rows = [r for r in rows if not r.get("variant")]
    out = []
    for metric in (*E_METRICS, "rmse"):
        if metric == "rmse":
            methods = sorted({r["method"] for r in rows if not r["method"].startswith("tsp")})
        else:
            methods = [m for m in COHERENT if any(r["method"] == m for r in rows)]
        best = None
        for m in methods:
            b = best_mode(rows, m, metric)
            if b is not None and (best is None or b[1] < best[2]):
                best = (m, b[0], b[1])
        mine = None if me is None else me.get(metric)
        ok = None if mine is None or best is None else bool(mine <= best[2])
        out.append({"metric": metric, "tsp": mine, "rival": best[0] if best else None,
                    "rival_mode": best[1] if best else None,
                    "rival_value": best[2] if best else None, "met": ok,
                    "ratio": mine / best[2] if ok is not None and best[2] > 0 else None})
    return out


def all_targets(rows: Sequence[dict], subject: str = "tsp") -> list[dict]:
    """:func:`check_targets` for every case and reference, each result with its ``case`` and
    ``reference``."""
    out = []
    keys = list(dict.fromkeys((r["case"], r["reference"]) for r in rows))
    for case, ref in keys:
        sub = [r for r in rows if r["case"] == case and r["reference"] == ref]
        for t in check_targets(sub, subject):
            out.append({"case": case, "reference": ref, **t})
    return out


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def _f(v: float | None, digits: int = 4) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


#: Names of the runs' methods in tables and charts.
LABELS = {**{m.name: m.label for m in METHODS.values()}, "tsp": "tsp", "tsp-paper": "tsp (paper)",
          EXACT_RUN: "one light per pixel"}


def targets_table(targets: Sequence[dict]) -> list[str]:
    """Markdown: one row per case and reference, each target's values and verdict."""
    keys = list(dict.fromkeys((t["case"], t["reference"]) for t in targets))
    by = {(t["case"], t["reference"], t["metric"]): t for t in targets}
    lines = ["| case | reference | E(t): tsp / best of q2-tree, STS | E(t) / mean: tsp / best "
             "| RMSE: tsp / best baseline |", "|---|---|---|---|---|"]

    def cell(t: dict | None) -> str:
        if t is None:
            return "-"
        mark = {True: "**met**", False: "missed", None: "?"}[t["met"]]
        rival = f"{LABELS.get(t['rival'], t['rival'])}, {t['rival_mode']}" if t["rival"] else "-"
        return f"{_f(t['tsp'])} / {_f(t['rival_value'])} ({rival}): {mark}"

    for case, ref in keys:
        lines.append(f"| {case} | {ref} | " + " | ".join(
            cell(by.get((case, ref, m))) for m in ("E", "E_norm", "rmse")) + " |")
    return lines


def case_table(rows: Sequence[dict]) -> list[str]:
    """Markdown: every run of one case against both references."""
    runs = list(dict.fromkeys(r["run"] for r in rows))
    by = {(r["run"], r["reference"]): r for r in rows}
    lines = ["| method | budget | lights | RMSE (envmap) | E(t) | E(t) / mean | RMSE (1 light/"
             "pixel) | E(t) | E(t) / mean | E(t) in 2 % of pixels | STS cell frames |",
             "|" + "---|" * 11]
    for name in runs:
        a, b = by.get((name, "envmap"), {}), by.get((name, "pixels"), {})
        r = a or b
        lines.append(f"| {LABELS.get(r['method'], r['method'])} | {r['mode']} | "
                     f"{_f(r['lights'], 4)} | " + " | ".join(
                         _f(x.get(m)) for x in (a, b) for m in METRICS)
                     + f" | {_f((b or a).get('E_hot'), 2)} | {_f(r.get('sts_cell_frames'), 3)} |")
    return lines


#: What the rendered ``room`` E(t) of ``tsp`` is made of, measured once (not regenerated).
ROOM_NOTE = (
    "## Why rendered `room` flickers more than the probe says",
    "",
    "Measured once (22 Dec 2026, main e17c2b9, `room-reading_room` against `pixels`, this "
    "study's settings; the `tsp-no-contrast` rows of the tables below repeat the first "
    "comparison in every run of the study): tsp's rendered E(t) rose from 0.0115 to 0.0147 with "
    "the flicker remedies while the diffuse probe's fell (`FLICKER.md`). The whole rise is "
    "`hysteresis_contrast`: without it the per-frame E(t) are those of the run before the "
    "remedies bit for bit (0.01145), and `steady_merge` does not change `room` at all. It all "
    "comes after the floor lamp switches on at frame 12 (frames 13-23: 0.0188 -> 0.0250; frames "
    "1-11: 0.0031 -> 0.0033), and 70 % of tsp's E(t) after the switch sits in 2 % of the "
    "pixels, the lamp's highlight on the glossy table top (`roughplastic`, alpha 0.06). A "
    "highlight is a copy of the few lights of the lamp and shows every move of them, which the "
    "diffuse probe averages away: near the brightest source tsp's kept lights move 1.24 degrees "
    "a frame (power-weighted; 1.53 without `hysteresis_contrast`) while the room turns 0.75 "
    "degree a frame, and STS's lights do not move (its cells stay put). No "
    "`hysteresis_contrast` closes the gap (0.5, 1, 2, 4, off: frames 13-23 at 0.0250, 0.0250, "
    "0.0226, 0.0210, 0.0188, STS 0.0059): it is the lights' direction on compact bright "
    "sources, not that remedy's threshold. The renders (point lights) are deterministic "
    "(`light_set_only`): "
    "noise is not a cause.",
    "",
)


def rays_line(subpixels: int) -> str:
    """Where the study's camera rays go, for its set-up line."""
    if subpixels == 1:
        return "through pixel centres"
    return (f"through the centres of a {subpixels}x{subpixels} grid in each pixel, every "
            "sample count below through each point, the pixel their mean (a box filter)")


def extent_line(cfg: dict) -> str:
    """The set-up's words for the light extent and samples of the light-set renders."""
    extent, spp = cfg.get("light_extent", "point"), int(cfg.get("spp", 1))
    if extent == "point":
        return f"as point lights (`light_extent` `point`: deterministic), {spp} spp."
    if cfg.get("tap_choice", "weight") == "class":
        tap = ("the pixel centre of one of four pixel classes, row and column parity, per "
               "sample, its bilinear weight times 4 as a factor: `tap_choice` `class`")
    else:
        tap = "drawn with their bilinear weights per sample: `tap_choice` `weight`"
    return (f"as lights of one texel's extent (`light_extent` `texel`: each light shines from "
            f"one of the four pixel centres around it, {tap}), "
            f"{spp} spp of `{cfg.get('sampler', 'multijitter')}`, one seed for every "
            "frame, every method with the same sample numbers (a light at a pixel centre, every "
            "baseline's but hsw's, renders as a point light).")


def _tsp_line(params: dict | None) -> str:
    """How ``COHERENCE.md`` names the parameters of ``tsp``."""
    return f"`{params}` (the rest its defaults)" if params else "its defaults"


def _shift_line(cases: Sequence[dict]) -> list[str]:
    """The set-up lines of a study with shifted cases or other lattices (none without)."""
    lines = []
    shifts = sorted({c.get("shift", 0) for c in cases})
    if shifts not in ([], [0]):
        lines.append("- Shifts (`--shift-columns=" + ",".join(str(d) for d in shifts) + "`): "
                     "the case `<case>-shift+d` is `<case>` with every frame rolled by d "
                     "columns (the environment turned about the vertical axis) before any "
                     "method or reference saw it.")
    sizes = sorted({c["tsp_params"]["n_superpixels"] for c in cases
                    if "n_superpixels" in c.get("tsp_params", {})})
    if sizes:
        lines.append("- Lattices (`--lattices " + ",".join(str(k) for k in sizes) + "`): the "
                     "case `<case>-n<k>` is `<case>` with tsp's `n_superpixels` at k (its seed "
                     "lattice), the baselines at its counts.")
    return lines


def over_shifts(targets: Sequence[dict], cases: Sequence[dict]) -> list[dict]:
    """The targets of each case, reference and metric over its draws: its shifts
    (:func:`shifted_cases`) and lattices (:func:`lattice_cases`).

    Returns
    -------
    list of dict
        ``{"case", "reference", "metric", "shifts", "met", "tsp", "rival_value"}``: ``case`` the
        name of the case drawn, ``shifts`` how many of its draws have a verdict, ``met`` at how
        many it was met, ``tsp`` and ``rival_value`` the means over those draws of tsp's value
        and of the best rival's (whichever it was at each). Empty when no case is a draw.
    """
    base = {c["name"]: c.get("base") or c["name"] for c in cases}
    if all(b == name for name, b in base.items()):
        return []
    groups: dict[tuple, list[dict]] = {}
    for t in targets:
        if t["met"] is not None:
            key = (base.get(t["case"], t["case"]), t["reference"], t["metric"])
            groups.setdefault(key, []).append(t)
    return [{"case": c, "reference": ref, "metric": m, "shifts": len(ts),
             "met": sum(t["met"] for t in ts),
             "tsp": float(np.mean([t["tsp"] for t in ts])),
             "rival_value": float(np.mean([t["rival_value"] for t in ts]))}
            for (c, ref, m), ts in groups.items()]


def shifts_table(rows: Sequence[dict]) -> list[str]:
    """Markdown of :func:`over_shifts`: one row per case and reference."""
    if not rows:
        return []
    keys = list(dict.fromkeys((r["case"], r["reference"]) for r in rows))
    by = {(r["case"], r["reference"], r["metric"]): r for r in rows}

    def cell(r: dict | None) -> str:
        if r is None:
            return "-"
        return f"{_f(r['tsp'])} / {_f(r['rival_value'])}: met at {r['met']} of {r['shifts']}"

    return ["## Over the shifts", "",
            "Means over a case's draws (its shifts and, with `--lattices`, tsp's superpixel "
            "counts) of tsp's value and of the best rival's at each draw, and at how many "
            "draws the target was met.", "",
            "| case | reference | E(t): tsp / best | E(t) / mean: tsp / best | RMSE: tsp / best |",
            "|---|---|---|---|---|",
            *(f"| {c} | {ref} | " + " | ".join(cell(by.get((c, ref, m)))
                                               for m in ("E", "E_norm", "rmse")) + " |"
              for c, ref in keys), ""]


def markdown(summary: dict) -> str:
    """``COHERENCE.md``."""
    cfg = summary["config"]
    rows, targets = summary["rows"], summary["targets"]
    met = [t for t in targets if t["met"] is not None]
    n_met = sum(1 for t in met if t["met"])
    by_metric = {m: [t for t in met if t["metric"] == m] for m in ("E", "E_norm", "rmse")}
    out = [
        "# Coherence study: flicker and accuracy on a fair comparison",
        "",
        f"Generated by `{summary.get('command') or 'python scripts/coherence_study.py'}` "
        f"(`mi_tspenv.studies.coherence_study`) in {summary['wall_s'] / 60:.1f} min; every "
        "number comes from `coherence.json` / `coherence.csv` / `coherence_frames.csv` here. "
        "Per-source decomposition of tsp's flicker: `FLICKER.md` (the `coherence` study).",
        "",
        "## Set-up",
        "",
        f"- {cfg['n_frames']} frames per case, film {cfg['film'][0]}x{cfg['film'][1]}, "
        f"environment {cfg['env_res'][0]}x{cfg['env_res'][1]}; light sets rendered with "
        "`manylights` with `light_set_only` (every light, one shadow ray each, no BSDF "
        f"sampling) {rays_line(cfg.get('subpixels', 1))}, " + extent_line(cfg),
        f"- `tsp`: {_tsp_line(cfg.get('tsp_params'))}.",
        *_shift_line(cfg.get("cases", ())),
        "- Budgets: `tsp` and `tsp (paper)` choose their own counts; every baseline runs with "
        "tsp's count of each frame (`frame`, the paper's protocol) and with a constant count, "
        "tsp's mean over the sequence (`constant`). A baseline's better mode is taken per "
        "metric.",
        f"- `tsp (paper)`: `{summary['paper_params']}`.",
        f"- References: Mitsuba's `envmap` with `direct`, {cfg['ref_spp']} spp of "
        "`multijitter`, one seed for every frame (`envmap`); one light per environment pixel "
        "(`pixels`, exact, deterministic).",
        "- E(t): Eq. 9 on luminance, mean over frames 1..T-1; `E(t) / mean`: the same with "
        "both images of each frame pair divided by the reference's mean luminance over the "
        "pair (comparable across cases).",
        "",
        "## Targets",
        "",
        "tsp's E(t) at most the lowest of q2-tree and STS (each in its better budget mode); "
        "tsp's RMSE at most every baseline's (either mode).",
        "",
        f"Met: {n_met} of {len(met)} (E(t): "
        f"{sum(t['met'] for t in by_metric['E'])}/{len(by_metric['E'])}, E(t) / mean: "
        f"{sum(t['met'] for t in by_metric['E_norm'])}/{len(by_metric['E_norm'])}, RMSE: "
        f"{sum(t['met'] for t in by_metric['rmse'])}/{len(by_metric['rmse'])}).",
        "",
        *targets_table(targets),
        "",
        *shifts_table(summary.get("over_shifts", [])),
        *band_table(summary.get("error_bands", [])),
        "## Every run, per case",
        "",
        "`STS cell frames`: the mean over frames of the mean number of frames the frame's STS "
        "cells span (their lights keep their place and id that long). `sts-energy-0.05`: STS as "
        "it was before it was tuned (`mi_tspenv/baselines/sts.py`), outside the targets. "
        f"`{', '.join(cfg.get('tsp_variants') or ()) or '-'}`: `tsp` variants, outside the "
        "targets. `E(t) in 2 % of pixels`: the share of the run's E(t) against `pixels` held by "
        "the 2 % of pixels with the most (0.02 when the flicker is spread evenly, near 1 when a "
        "highlight holds it; the `one light per pixel` row: against `envmap`). `one light per "
        "pixel`: the exact light set (the `pixels` reference) against `envmap`, outside the "
        "targets: what every light-set method tends to as its count grows, so an `envmap` "
        "target below it is out of reach of any light set rendered this way.",
        "",
        *ROOM_NOTE,
    ]
    for case in dict.fromkeys(r["case"] for r in rows):
        out += [f"### {case}", "", *case_table([r for r in rows if r["case"] == case]), "",
                "E(t) per frame: " + ", ".join(
                    f"[{ref}](charts/coherence_{case}_{ref}.svg)" for ref in REFERENCES), ""]
    out += ["## Files", "",
            "- `charts/coherence_<case>_<reference>.svg`: E(t) frame by frame of tsp, tsp "
            "(paper), q2-tree and STS (each in its better budget mode).",
            "- `coherence.json`: the configuration, every summary row and target.",
            "- `coherence.csv`: one row per case, reference and run; `coherence_frames.csv`: "
            "one row per case, reference, run and frame (RMSE, E(t), E(t) / mean).", ""]
    return "\n".join(out)


#: Colours of the runs in the per-frame charts.
CHART_COLOURS = {**{m.name: m.colour for m in METHODS.values()}, "tsp-paper": "#ff7f0e"}


def e_charts(summary: dict, frame_rows: Sequence[dict]) -> dict[str, str]:
    """Per case and reference, E(t) frame by frame of ``tsp``, ``tsp (paper)`` and q2-tree
    and STS in their better budget mode (for E(t)): ``coherence_<case>_<ref>`` -> SVG."""
    from ..report.charts import line_chart

    out = {}
    for case in dict.fromkeys(r["case"] for r in summary["rows"]):
        for ref in REFERENCES:
            rows = [r for r in summary["rows"] if r["case"] == case and r["reference"] == ref
                    and not r.get("variant")]
            runs = [("tsp", LABELS["tsp"]), ("tsp-paper", LABELS["tsp-paper"])]
            for m in COHERENT:
                b = best_mode(rows, m, "E")
                if b is not None:
                    runs.append((f"{m}-{b[0]}", f"{LABELS[m]} ({b[0]})"))
            series = []
            for name, label in runs:
                pts = [(r["frame"], r["E"]) for r in frame_rows if r["case"] == case
                       and r["reference"] == ref and r["run"] == name and r["frame"] > 0]
                if pts:
                    key = name if name == "tsp-paper" else name.split("-")[0]
                    series.append({"name": label, "colour": CHART_COLOURS[key],
                                   "xs": [p[0] for p in pts], "ys": [p[1] for p in pts]})
            if series:
                out[f"coherence_{case}_{ref}"] = line_chart(
                    series, f"{case}: E(t) against {ref}", "frame", "E(t) (Eq. 9)", log_y=True)
    return out


def write(summary: dict, frame_rows: Sequence[dict], out: Path) -> Path:
    """Write ``coherence.json``, ``coherence.csv``, ``coherence_frames.csv``,
    ``charts/coherence_*.svg`` (:func:`e_charts`) and ``COHERENCE.md`` into ``out``; the
    Markdown's path."""
    from ..fileio import atomic_write_bytes, write_json
    from ..report.evaluate import _jsonable, write_csv

    out.mkdir(parents=True, exist_ok=True)
    (out / "charts").mkdir(exist_ok=True)
    for name, svg in e_charts(summary, frame_rows).items():
        atomic_write_bytes(out / "charts" / f"{name}.svg", svg.encode())
    write_json(out / "coherence.json", _jsonable(summary))
    write_csv(out / "coherence.csv", summary["rows"], COLUMNS)
    write_csv(out / "coherence_frames.csv", frame_rows, FRAME_COLUMNS)
    md = out / "COHERENCE.md"
    atomic_write_bytes(md, markdown(summary).encode())
    return md


def study(cfg: CoherenceConfig, log: Callable[[str], None] = _log,
          command: str | None = None) -> tuple[dict, list[dict]]:
    """Run the study: ``(summary, frame_rows)`` (see :func:`write`)."""
    t_start = time.perf_counter()
    rows: list[dict] = []
    frame_rows: list[dict] = []
    band_rows: list[dict] = []
    for case in cfg.cases:
        t0 = time.perf_counter()
        frames = load_case_frames(case, cfg.n_frames, cfg.env_res)
        runs = sample_case(frames, cfg.baselines, cfg.paper, cfg.sts_variants,
                           cfg.tsp_variants, {**cfg.tsp_params, **case.tsp_params})
        log(f"{case.name}: sampled {len(runs)} runs ({time.perf_counter() - t0:.1f} s)")
        images, refs = render_case(case, frames, runs, cfg, log)
        r, fr = case_rows(case, runs, images, refs, frames[0].shape[0] * frames[0].shape[1])
        rows += r
        frame_rows += fr
        if cfg.error_bands:
            band_rows += case_band_rows(case, frames, runs, r, refs["pixels"], cfg, log)
    summary = {"config": {**asdict(cfg), "cases": [asdict(c) for c in cfg.cases]},
               "command": command, "paper_params": paper_params() if cfg.paper else None,
               "wall_s": time.perf_counter() - t_start, "rows": rows,
               "targets": all_targets(rows)}
    summary["over_shifts"] = over_shifts(summary["targets"], summary["config"]["cases"])
    summary["error_bands"] = band_rows
    return summary, frame_rows


def case_band_rows(case: Case, frames: Sequence[np.ndarray], runs: dict[str, dict],
                   rows: Sequence[dict], pixels: Sequence[np.ndarray], cfg: CoherenceConfig,
                   log: Callable[[str], None] = _log) -> list[dict]:
    """:attr:`CoherenceConfig.error_bands` of one case: ``tsp`` and its rivals against
    ``pixels`` (the baseline runs of its RMSE and E(t) targets, :func:`check_targets`; a run
    without strata left out, :func:`~.error_bands.has_strata`), each band's renders scored
    against the references' renders ``pixels``.

    Returns
    -------
    list of dict
        ``{"case", "band", "run", "rmse", "E", "lights", "columns"}`` per band and run: first
        ``band`` ``"all"`` (the runs' own values from ``rows``, their mean count of lights and
        ``columns`` None), then each band (RMSE and E(t) against ``pixels``, and
        :func:`~.error_bands.band_shape`'s lights in the band and columns they span, means
        over the frames).
    """
    from .error_bands import band_name, band_runs, band_shape, check_bands, has_strata

    check_bands(cfg.error_bands, frames[0].shape[0])
    mine = [r for r in rows if r["reference"] == "pixels"]
    rivals = [f"{t['rival']}-{t['rival_mode']}" for t in check_targets(mine)
              if t["metric"] in ("rmse", "E") and t["rival"] is not None]
    names = [n for n in dict.fromkeys(["tsp", *rivals]) if has_strata(runs[n]["results"])]
    own = {r["run"]: r for r in mine}
    out = [{"case": case.name, "band": "all", "run": name, "rmse": own[name]["rmse"],
            "E": own[name]["E"], "lights": own[name]["lights"], "columns": None}
           for name in names]
    hybrid = {}  # every band's runs, rendered in one session
    for band in cfg.error_bands:
        hybrid.update(band_runs(runs, names, frames, band))
    images, _ = render_case(case, frames, hybrid, cfg, log, references=False)
    for band in cfg.error_bands:
        for name in names:
            fm = frame_metrics(images[f"{name}@{band_name(band)}"], pixels)
            lights, columns = np.array([band_shape(r, band)
                                        for r in runs[name]["results"]]).mean(axis=0)
            out.append({"case": case.name, "band": band_name(band), "run": name,
                        "rmse": _mean(fm["rmse"]), "E": _mean(fm["E"]),
                        "lights": float(lights), "columns": float(columns)})
    return out
