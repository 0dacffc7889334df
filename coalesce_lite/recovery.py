"""Does test-time optimisation put a misplaced part back?  A protocol with a known answer.

The paper's claim for test-time optimisation (section 3.3) is that it repairs
placements the alignment network got wrong. The Chamfer tables cannot show that
directly, so this protocol asks the question with a known answer: take a held-out
shape with its eroded parts at their true placement, move **one** part by a known
offset ``d`` (a fixed length in a random direction), run the optimisation, and
measure how much of the offset is left.

Only the *relative* placement is measured. In the joint frame the objective cannot
see a common translation of all parts (:mod:`coalesce_lite.tto` keeps the mean
translation of the present parts at zero), so putting the moved part back may also
shift the others by ``d / K``. The offset left is therefore

    r = (mean displacement of the moved part's points) - (mean displacement of the other parts' points)

from their true positions, and the protocol reports ``|r|`` and ``|r| / |d|`` (0: put
back exactly; 1: not moved; above 1: moved further off). A shape is only used when
at least two parts are present.

>>> rows = displacement_recovery("mug", offsets=(0.02,), count=1)      # doctest: +SKIP
>>> rows[0]["part"], rows[0]["offset"], 0 <= rows[0]["left_ratio"]      # doctest: +SKIP
('handle', 0.02, True)
"""
from __future__ import annotations

import time

import numpy as np

from ._checks import check_category, check_positive_int, check_seed
from .settings import KEPT_AREA

__all__ = ["OFFSETS", "displacement_recovery", "recovery_summary"]

#: Offsets (bbox-diagonal units) of the protocol: up to the jitter protocol's 0.04.
OFFSETS = (0.01, 0.02, 0.04)


def _direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def displacement_recovery(category: str, *, offsets=OFFSETS, count: int = 10, seed: int = 0,
                          model=None, tto_options=None, rounds: int = 25, seeds=None,
                          progress: bool = False) -> list:
    """Move one part of each shape by each offset, optimise, and measure the offset left.

    For every shape (held-out seeds 4, 9, 14, ... unless ``seeds`` is given), every present
    part in turn (the moved part; the others stay at their true placement) and every offset,
    the direction is drawn from ``seed``, the shape seed, the part and the offset, so runs
    are identical.

    Parameters
    ----------
    category : {"chair", "mug"}
    offsets : sequence of float > 0, default (0.01, 0.02, 0.04)
        Lengths of the displacement.
    count : int >= 1, default 10
        Shapes (ignored when ``seeds`` is given).
    seed : int, default 0
        Seeds the directions and the point sampling.
    model : JointSynthesisNet, optional
        Default: the shipped joint network of the category.
    tto_options : dict, optional
        Keyword arguments of :func:`coalesce_lite.tto.test_time_optimize` over those of
        ``assemble`` (:data:`coalesce_lite.assembly.TTO_DEFAULTS`).
    rounds : int >= 1, default 25
    seeds : sequence of int, optional
        Generator seeds to use instead of the held-out ones (e.g. training seeds, to choose
        settings without touching the test shapes).
    progress : bool, default False

    Returns
    -------
    list of dict
        One per (shape, part, offset): ``shape_seed``, ``part``, ``offset``, ``left`` (|r|),
        ``left_ratio`` (|r| / offset), ``scale_change`` (|s - 1| of the moved part),
        ``objective_before``, ``objective_after``, ``seconds``.

    Raises
    ------
    ValueError
        Unknown category, bad offsets, count or seed, bad ``tto_options``.
    """
    import data_gen
    from tqdm.auto import tqdm

    from .assembly import part_clouds, tto_settings
    from .erosion import erode
    from .evaluation import held_out_seeds
    from .tto import test_time_optimize

    category = check_category(category)
    seed = check_seed(seed)
    rounds = check_positive_int(rounds, "rounds")
    try:
        offsets = tuple(float(o) for o in offsets)
    except (TypeError, ValueError):
        raise ValueError(f"offsets must be a sequence of numbers, got {offsets!r}") from None
    if not offsets or not all(np.isfinite(o) and o > 0 for o in offsets):
        raise ValueError(f"offsets must be positive numbers, got {offsets!r}")
    shape_seeds = held_out_seeds(check_positive_int(count, "count")) if seeds is None else \
        [check_seed(s) for s in seeds]
    options = tto_settings(tto_options)
    if model is None:
        from .pretrained import load_pretrained
        model = load_pretrained("joints", category)[0]
    names = list(data_gen.PART_NAMES[category])
    rows = []
    bar = tqdm(shape_seeds, desc=f"{category} recovery", disable=not progress)
    for shape_seed in bar:
        shape = data_gen.generate(category, shape_seed)
        parts = {k: v for k, v in erode(shape.mesh, shape.face_labels, shape.part_names).items()
                 if v is not None}
        points, normals, present, _, distance = part_clouds(parts, names, seed, kept=KEPT_AREA[category],
                                                            distances=True)
        if present.sum() < 2:
            continue
        for k in np.flatnonzero(present):
            for j, offset in enumerate(offsets):
                rng = np.random.default_rng([seed, shape_seed, int(k), j])
                d = offset * _direction(rng)
                moved = points.copy()
                moved[k] += d.astype(np.float32)
                t = time.perf_counter()
                r = test_time_optimize(model, moved, normals, present, rounds=rounds, seed=seed,
                                       distances=distance, category=category, **options)
                seconds = time.perf_counter() - t
                shift = r.points.astype(np.float64) - points.astype(np.float64)      # from the truth
                mean_shift = shift.mean(axis=1)                                       # (P, 3)
                others = [i for i in np.flatnonzero(present) if i != k]
                left = mean_shift[k] - mean_shift[others].mean(axis=0)
                rows.append({"shape_seed": int(shape_seed), "part": names[k], "offset": offset,
                             "left": float(np.linalg.norm(left)),
                             "left_ratio": float(np.linalg.norm(left) / offset),
                             "scale_change": float(abs(r.scale[k] - 1.0)),
                             "objective_before": r.objective_before,
                             "objective_after": r.objective_after, "seconds": seconds})
    return rows


def recovery_summary(rows: list) -> str:
    """A Markdown table of :func:`displacement_recovery` rows: mean offset left per (part, offset).

    The last column is the share of cases in which at least half of the offset was removed.
    """
    if not rows:
        raise ValueError("no rows to summarise")
    lines = ["| part | offset | cases | mean offset left | left / offset | half removed |",
             "|---|---:|---:|---:|---:|---:|"]
    keys = sorted({(r["part"], r["offset"]) for r in rows}, key=lambda k: (k[1], k[0]))
    for part, offset in keys + [("all", o) for o in sorted({r["offset"] for r in rows})]:
        mine = [r for r in rows if r["offset"] == offset and (part == "all" or r["part"] == part)]
        lines.append(f"| {part} | {offset:g} | {len(mine)} | {np.mean([r['left'] for r in mine]):.4f} | "
                     f"{np.mean([r['left_ratio'] for r in mine]):.2f} | "
                     f"{np.mean([r['left_ratio'] <= 0.5 for r in mine]):.2f} |")
    return "\n".join(lines) + "\n"
