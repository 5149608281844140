"""Perception's library calls against the hand-written code they replaced: k-means and NMS, time and results.

Run: ``.venv/bin/python benchmarks/bench_perception_libs.py [--frames 30] [--repeats 5] [--seed 0]``

On one core (BLAS and OpenMP limited to one thread before numpy loads), two comparisons:

- k-means: on the clustering problems perception really solves (the voxels and seeds of
  ``vosa.perception.kmeans_start`` for ``bench_perception``'s 640x480 synthetic frames, top-down and forward,
  2-4 objects, plus the same voxels seeded by k-means++), the milliseconds per call of
  ``vosa.perception.kmeans_labels`` (scikit-learn's ``KMeans``, init given, n_init=1, the config's max_iter and
  tol) and of ``handwritten_kmeans``, the Lloyd iteration perception used before; and whether the labels agree.
- NMS: YOLOv5-like candidate sets (2-6 objects, 5-200 jittered boxes each, three classes; what survives the
  confidence threshold of a 640x640 prediction), the milliseconds per call of ``vosa.yolo.nms`` (OpenCV's
  ``cv2.dnn.NMSBoxes``) and of ``handwritten_nms``, per class (as ``decode`` runs it first) and across classes
  on the boxes that per-class NMS kept (the merge); and whether the kept indices agree.

Also prints perception's whole median per frame (``perceive``) against its budget, 15 ms, the target
``bench_perception`` holds it to: a library call is kept unless it costs the frame that budget.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from sklearn.cluster import kmeans_plusplus  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_perception import VIEWS, make_frames  # noqa: E402

from vosa.counting import GeometricCounter  # noqa: E402
from vosa.perception import PerceptionConfig, above_table_cloud, kmeans_labels, kmeans_start, perceive  # noqa: E402
from vosa.yolo import nms  # noqa: E402

FRAME_BUDGET_MS = 15.0


def handwritten_kmeans(points: np.ndarray, init: np.ndarray, max_iter: int = 300, tol: float = 1e-4) -> np.ndarray:
    """The labels of Lloyd's k-means from ``init``, written as scikit-learn's ``KMeans`` runs it (the code
    perception used before): data and init centred on the data mean; assign to the nearest centre (first on
    ties), move the centres to their points' means, an emptied cluster taking the point farthest from its
    centre; stop when no label changes or the squared centre shift falls to ``tol`` times the mean per-feature
    variance, then relabel once against the final centres."""
    x = np.asarray(points, dtype=float)
    centres = np.array(init, dtype=float)
    tol_abs = float(np.mean(np.var(x, axis=0)) * tol)
    mean = x.mean(axis=0)
    x = x - mean
    centres -= mean
    x_sq = np.einsum("ij,ij->i", x, x)
    labels = np.full(len(x), -1, dtype=np.intp)
    strict = False
    for _ in range(max_iter):
        new_labels, dist = _assign(x, x_sq, centres)
        new_centres = _update(x, new_labels, centres, dist)
        shift = float(np.sum((new_centres - centres) ** 2))
        centres = new_centres
        if np.array_equal(new_labels, labels):
            strict = True
            labels = new_labels
            break
        labels = new_labels
        if shift <= tol_abs:
            break
    if not strict:
        labels, _ = _assign(x, x_sq, centres)
    return labels


def _assign(x: np.ndarray, x_sq: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d2 = x_sq[:, None] - 2.0 * (x @ centres.T) + np.einsum("ij,ij->i", centres, centres)[None, :]
    labels = np.argmin(d2, axis=1)
    return labels, np.maximum(d2[np.arange(len(x)), labels], 0.0)


def _update(x: np.ndarray, labels: np.ndarray, old: np.ndarray, dist: np.ndarray) -> np.ndarray:
    k, d = old.shape
    weight = np.bincount(labels, minlength=k).astype(float)
    sums = np.stack([np.bincount(labels, weights=x[:, a], minlength=k) for a in range(d)], axis=1)
    empty = np.flatnonzero(weight == 0)
    if len(empty):
        far = np.argpartition(dist, -len(empty))[: -len(empty) - 1 : -1]
        for new_id, idx in zip(empty, far, strict=True):
            old_id = labels[idx]
            sums[old_id] -= x[idx]
            sums[new_id] = x[idx]
            weight[new_id] = 1.0
            weight[old_id] -= 1.0
    centres = old.copy()
    filled = weight > 0
    centres[filled] = sums[filled] / weight[filled, None]
    return centres


def handwritten_nms(
    boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, classes: np.ndarray | None = None
) -> np.ndarray:
    """Greedy NMS as a numpy loop (the code ``vosa.yolo`` used before): x1, y1, x2, y2 boxes; kept indices,
    best first; per class by YOLOv5's fixed 7680-pixel class offset."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
    if classes is not None:
        boxes = boxes + classes[:, None].astype(float) * 7680.0
    order = np.argsort(-np.asarray(scores, dtype=float), kind="stable")
    keep: list[int] = []
    while len(order):
        best = int(order[0])
        keep.append(best)
        rest = order[1:]
        order = rest[_iou(boxes[best], boxes[rest]) <= iou_threshold]
    return np.asarray(keep, dtype=np.intp)


def _iou(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    iw = np.clip(np.minimum(box[2], others[:, 2]) - np.maximum(box[0], others[:, 0]), 0, None)
    ih = np.clip(np.minimum(box[3], others[:, 3]) - np.maximum(box[1], others[:, 1]), 0, None)
    inter = iw * ih
    union = (box[2] - box[0]) * (box[3] - box[1]) + (others[:, 2] - others[:, 0]) * (others[:, 3] - others[:, 1])
    return np.where(union - inter > 0, inter / np.maximum(union - inter, 1e-12), 0.0)


def kmeans_problems(frames_per_view: int, seed: int, config: PerceptionConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """(x, init) pairs as perception builds them, with the counter's seeds and with k-means++ seeds."""
    counter = GeometricCounter()
    problems = []
    for view in VIEWS:
        for frame, _ in make_frames(frames_per_view, seed, view):
            voxels = above_table_cloud(frame, config).voxel_points
            components = counter.components(voxels, config)
            kept = voxels[components.labels >= 0]
            if components.count == 0 or len(kept) < components.count:
                continue
            x, init = kmeans_start(kept, components.count, components, config)
            problems.append((x, init))
            plus, _ = kmeans_plusplus(x, components.count, random_state=config.seed)
            problems.append((x, plus))
    return problems


def nms_problems(n_sets: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(boxes x1 y1 x2 y2, scores, classes) candidate sets in a 640x640 input, some boxes past its edges."""
    rng = np.random.default_rng(seed)
    sets = []
    for _ in range(n_sets):
        boxes, scores, classes = [], [], []
        for _ in range(int(rng.integers(2, 7))):
            n = int(rng.integers(5, 201))
            centre = rng.uniform(0, 640, 2)
            size = rng.uniform(20, 200, 2)
            c = rng.normal(centre, size * 0.08, (n, 2))
            wh = size * rng.uniform(0.8, 1.25, (n, 2))
            boxes.append(np.concatenate([c - wh / 2, c + wh / 2], axis=1))
            scores.append(rng.uniform(0.25, 0.95, n))
            classes.append(np.where(rng.random(n) < 0.8, rng.integers(0, 3), rng.integers(0, 3, n)))
        sets.append((np.concatenate(boxes), np.concatenate(scores).astype(np.float32),
                     np.concatenate(classes).astype(np.intp)))
    return sets


def per_call_ms(fn: Callable[[], object], repeats: int) -> float:
    """The median of ``repeats`` timed calls, milliseconds."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30, help="frames per view")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = PerceptionConfig()

    with threadpool_limits(limits=1):
        problems = kmeans_problems(args.frames, args.seed, config)
        sizes = [len(x) for x, _ in problems]
        ours_ms, lib_ms, same = [], [], 0
        for x, init in problems:
            lib = kmeans_labels(x, init, config.kmeans_max_iter, config.kmeans_tol)
            same += int(np.array_equal(lib, handwritten_kmeans(x, init, config.kmeans_max_iter, config.kmeans_tol)))
            lib_ms.append(per_call_ms(lambda x=x, init=init: kmeans_labels(x, init, config.kmeans_max_iter,
                                                                           config.kmeans_tol), args.repeats))
            ours_ms.append(per_call_ms(lambda x=x, init=init: handwritten_kmeans(x, init, config.kmeans_max_iter,
                                                                                 config.kmeans_tol), args.repeats))
        print(f"k-means: {len(problems)} problems from {args.frames} frames per view, {min(sizes)}-{max(sizes)} "
              f"voxels (median {int(np.median(sizes))}), k 1-{max(len(i) for _, i in problems)}, one core")
        print(f"  hand-written Lloyd:          median {np.median(ours_ms):6.3f} ms, max {max(ours_ms):6.3f} ms")
        print(f"  scikit-learn KMeans:         median {np.median(lib_ms):6.3f} ms, max {max(lib_ms):6.3f} ms "
              f"({np.median(lib_ms) / np.median(ours_ms):.2f}x the hand-written median)")
        print(f"  labels identical: {same}/{len(problems)}")

        candidates = nms_problems(60, args.seed)
        # The merge runs on what per-class NMS kept, as ``decode`` runs it.
        survivors = []
        for boxes, scores, classes in candidates:
            kept = nms(boxes, scores, 0.45, classes)
            survivors.append((boxes[kept], scores[kept], classes[kept]))
        for label, sets, per_class, threshold in (("per class, IoU 0.45", candidates, True, 0.45),
                                                  ("merge of the survivors, IoU 0.9", survivors, False, 0.9)):
            counts = [len(s) for _, s, _ in sets]
            ours_ms, lib_ms, same = [], [], 0
            for boxes, scores, classes in sets:
                cls = classes if per_class else None
                same += int(np.array_equal(nms(boxes, scores, threshold, cls),
                                           handwritten_nms(boxes, scores, threshold, cls)))
                lib_ms.append(per_call_ms(lambda b=boxes, s=scores, c=cls, t=threshold: nms(b, s, t, c),
                                          args.repeats))
                ours_ms.append(per_call_ms(lambda b=boxes, s=scores, c=cls, t=threshold: handwritten_nms(b, s, t, c),
                                           args.repeats))
            print(f"NMS {label}: {len(sets)} candidate sets of {min(counts)}-{max(counts)} boxes "
                  f"(median {int(np.median(counts))})")
            print(f"  hand-written loop:           median {np.median(ours_ms):6.3f} ms, max {max(ours_ms):6.3f} ms")
            print(f"  OpenCV NMSBoxes:             median {np.median(lib_ms):6.3f} ms, max {max(lib_ms):6.3f} ms "
                  f"({np.median(lib_ms) / np.median(ours_ms):.2f}x the hand-written median)")
            print(f"  kept indices identical: {same}/{len(sets)}")

        counter = GeometricCounter()
        frame_ms = []
        for view in VIEWS:
            frames = make_frames(args.frames, args.seed, view)
            perceive(frames[0][0], config, counter)
            frame_ms.extend(per_call_ms(lambda f=frame: perceive(f, config, counter), args.repeats)
                            for frame, _ in frames)
        median = float(np.median(frame_ms))
        print(f"perceive with the libraries: median {median:6.2f} ms, p90 {np.percentile(frame_ms, 90):6.2f} ms per "
              f"frame; budget {FRAME_BUDGET_MS:.0f} ms: {'met' if median < FRAME_BUDGET_MS else 'NOT met'}")


if __name__ == "__main__":
    main()
