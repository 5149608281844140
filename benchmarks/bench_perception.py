"""Perception speed and accuracy: ours (geometric counter) against the authors' pipeline, side by side.

Run: ``.venv/bin/python benchmarks/bench_perception.py [--frames 30] [--repeats 3] [--seed 0]``

On one core (BLAS and OpenMP limited to one thread before numpy loads): the same 640x480 synthetic RGB-D
frames (2-4 bright objects, D435i-like noise and dropouts) go through ``vosa.perception.perceive`` with the
default ``PerceptionConfig`` and ``GeometricCounter``, and through ``authors_pipeline.authors_centroids`` with
the true k (as YOLO would give it), alternately per frame. Prints the median and p90 milliseconds per frame of
each, the ratio, the count accuracy of ours, and the centroid errors of both against the visible surface's
centroid (the mean of the object's noise-free segmentation-mask points above the 1 cm table threshold),
matched one to one. Two sets of frames, each reported on its own: "top-down" (cameras 0.5-0.65 m above the
table looking down at the objects, as a top-down wrist camera) and "forward" (level cameras about 0.145 m above
the table looking along +x, as the authors' wrist camera at their sensing pose, seeing the objects from the
front; only layouts in which every object is visible as one piece). Targets: ours under 15 ms median and at
least 3x faster than theirs.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from authors_pipeline import authors_centroids  # noqa: E402

from vosa.camera import CameraIntrinsics, RGBDFrame  # noqa: E402
from vosa.counting import GeometricCounter  # noqa: E402
from vosa.perception import PerceptionConfig, perceive  # noqa: E402
from vosa.synthetic import (  # noqa: E402
    DepthModel,
    level_pose,
    look_at,
    random_scene,
    render,
    visible_surface_centroid,
)

VIEWS = ("top-down", "forward")


def make_frames(n: int, seed: int, view: str = "top-down") -> list[tuple[RGBDFrame, np.ndarray]]:
    """``n`` noisy 640x480 frames with their reference centroids (k, 3), metres, base frame."""
    rng = np.random.default_rng(seed)
    intr = CameraIntrinsics.d435i_color(640, 480)
    out = []
    while len(out) < n:
        # The authors' crop keeps y in (0.20, 0.70): the objects stay inside it.
        if view == "top-down":
            scene = random_scene(rng, int(rng.integers(2, 5)), region_x=(0.52, 0.80), region_y=(0.24, 0.56))
            eye = (rng.uniform(0.25, 0.40), rng.uniform(0.30, 0.50), rng.uniform(0.50, 0.65))
            target = (rng.uniform(0.62, 0.70), rng.uniform(0.36, 0.44), 0.0)
            pose = look_at(eye, target)
        else:
            scene = random_scene(rng, int(rng.integers(2, 5)), region_x=(0.55, 0.88), region_y=(0.26, 0.60))
            eye = (rng.uniform(0.15, 0.22), rng.uniform(0.38, 0.48), rng.uniform(0.12, 0.17))
            pose = level_pose(eye, yaw=rng.uniform(-0.12, 0.12), pitch_down=rng.uniform(0.0, 0.12))
        clean = render(scene, intr, pose, depth_model=DepthModel.ideal())
        refs = [visible_surface_centroid(clean, i + 1, 0.01) for i in range(len(scene.objects))]
        if any(r is None for r in refs):
            continue
        if view == "forward" and not all(_one_visible_piece(clean.segmentation == i + 1)
                                         for i in range(len(scene.objects))):
            continue
        frame = render(scene, intr, pose, rng=rng, time=float(len(out)))
        out.append((frame, np.array(refs)))
    return out


def _one_visible_piece(mask: np.ndarray, min_pixels: int = 1500) -> bool:
    """The object is seen as one connected piece of at least ``min_pixels``: countable from this view (one hidden
    behind another, or split in two by a narrower one in front, is not)."""
    from scipy import ndimage

    return int(np.count_nonzero(mask)) >= min_pixels and ndimage.label(mask, np.ones((3, 3)))[1] == 1


def matched_errors(found: np.ndarray | None, truth: np.ndarray) -> np.ndarray:
    """Distances (m) of a one-to-one matching of ``found`` to ``truth``; unmatched truths count as inf."""
    if found is None or len(found) == 0:
        return np.full(len(truth), np.inf)
    cost = np.linalg.norm(truth[:, None, :] - found[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    errs = np.full(len(truth), np.inf)
    errs[rows] = cost[rows, cols]
    return errs


def describe(errors_m: list[float]) -> str:
    e = np.asarray(errors_m) * 1000.0
    finite = e[np.isfinite(e)]
    missed = int(np.sum(~np.isfinite(e)))
    if len(finite) == 0:
        return f"all {missed} missed"
    return (f"median {np.median(finite):6.2f} mm, p90 {np.percentile(finite, 90):6.2f} mm, "
            f"max {finite.max():6.2f} mm, missed {missed}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    config = PerceptionConfig()
    met = True
    for view in VIEWS:
        frames = make_frames(args.frames, args.seed, view)
        met &= run_view(view, frames, config, args.repeats)
    print(f"  all targets: {'met' if met else 'NOT met'}")


def run_view(view: str, frames: list[tuple[RGBDFrame, np.ndarray]], config: PerceptionConfig, repeats: int) -> bool:
    """Time and score both pipelines on ``frames``, print the figures; whether our targets are met."""
    full_res = dataclasses.replace(config, stride=1)
    counter = GeometricCounter()
    ours_ms: list[float] = []
    full_ms: list[float] = []
    full_err: list[float] = []
    theirs_ms: list[float] = []
    ours_err: list[float] = []
    theirs_err: list[float] = []
    theirs_err_no_offset: list[float] = []
    counts_right = 0
    with threadpool_limits(limits=1):
        # One untimed pass warms caches and imports on both sides.
        perceive(frames[0][0], config, counter)
        authors_centroids(frames[0][0], len(frames[0][1]))
        for rep in range(repeats):
            for frame, truth in frames:
                t0 = time.perf_counter()
                result = perceive(frame, config, counter)
                t1 = time.perf_counter()
                theirs = authors_centroids(frame, len(truth))
                t2 = time.perf_counter()
                every_pixel = perceive(frame, full_res, counter)
                t3 = time.perf_counter()
                ours_ms.append((t1 - t0) * 1e3)
                theirs_ms.append((t2 - t1) * 1e3)
                full_ms.append((t3 - t2) * 1e3)
                if rep == 0:
                    full_err.extend(matched_errors(every_pixel.positions, truth))
                    counts_right += int(result.count == len(truth))
                    ours_err.extend(matched_errors(result.positions, truth))
                    theirs_err.extend(matched_errors(theirs, truth))
                    if theirs is not None:
                        theirs_err_no_offset.extend(matched_errors(theirs - np.array([0.025, -0.01, 0.0]), truth))
                    else:
                        theirs_err_no_offset.extend([np.inf] * len(truth))

    om, op = np.median(ours_ms), np.percentile(ours_ms, 90)
    tm, tp = np.median(theirs_ms), np.percentile(theirs_ms, 90)
    n_obj = sum(len(t) for _, t in frames)
    print(f"perception benchmark, {view} view: {len(frames)} frames 640x480, {n_obj} objects, {repeats} repeats, "
          "one core")
    print(f"  ours   (geometric, stride {config.stride}, {config.voxel_size_m * 100:.0f} cm voxels): "
          f"median {om:6.2f} ms, p90 {op:6.2f} ms")
    print(f"  ours   (geometric, stride 1, every pixel):  median {np.median(full_ms):6.2f} ms, "
          f"p90 {np.percentile(full_ms, 90):6.2f} ms")
    print(f"  theirs (colour filter, 5 cm voxels, KMeans n_init=5):    median {tm:6.2f} ms, p90 {tp:6.2f} ms")
    print(f"  speed-up (their median / our median): {tm / om:5.2f}x")
    print(f"  our counts exact: {counts_right}/{len(frames)} frames")
    print(f"  centroid error, ours:                   {describe(ours_err)}")
    print(f"  centroid error, ours at stride 1:       {describe(full_err)}")
    print(f"  centroid error, theirs (with offset):   {describe(theirs_err)}")
    print(f"  centroid error, theirs (offset removed): {describe(theirs_err_no_offset)}")
    print(f"  targets: ours median < 15 ms: {'met' if om < 15 else 'NOT met'}; "
          f">= 3x faster: {'met' if tm / om >= 3 else 'NOT met'}")
    return bool(om < 15 and tm / om >= 3)


if __name__ == "__main__":
    main()
