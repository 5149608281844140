"""How many objects are on the table: the k of perception's k-means.

Counters are pluggable: anything with ``count(points_base, frame, config) -> int`` is an ``ObjectCounter``.

- ``GeometricCounter`` (the embedded default): connected components of the above-table points on an x-y
  occupancy grid (a height map's footprint), with a minimum size. Needs no model. Objects whose footprints are
  3 cm or more apart never touch on the 1 cm grid (at least two empty cells between them), so they count apart.
  Seen from above, an object's footprint is its top face; from the front (the authors' level sensing pose) it
  is the arc or line of its visible front and side faces, still one connected piece: perception first drops
  the samples of faces seen edge-on, which lie centimetres apart along the line of sight and would form
  separate columns (``vosa.perception``, ``max_depth_step_m``). An object split in two by a narrower one in
  front of it counts twice; one hidden behind another is not counted.
- ``YoloCounter`` (``vosa.yolo``): the paper's choice, the number of YOLOv5 detections in the colour image.
- ``OracleCounter``: the simulator's true count (a fixed number or a callable on the frame); tests and
  diagnostics only, never the default for VOSA.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from scipy import ndimage

from vosa.arrays import FloatArray, IndexArray
from vosa.camera import RGBDFrame

if TYPE_CHECKING:
    from vosa.perception import PerceptionConfig

COUNTER_NAMES: tuple[str, ...] = ("geometric", "yolo", "oracle")


@runtime_checkable
class ObjectCounter(Protocol):
    """Counts the objects in one frame.

    points_base: (N, 3) metres, base frame, the voxel-downsampled above-table points inside the workspace (one
    point per occupied voxel, the mean of its points). frame: the RGB-D frame they came from (a detector looks
    at ``frame.rgb``). config: the perception configuration in use. Returns k >= 0.
    """

    def count(self, points_base: FloatArray, frame: RGBDFrame, config: PerceptionConfig) -> int: ...


@dataclass(frozen=True, eq=False)
class Components:
    """Connected components of a point cloud's footprint.

    count: components with at least the minimum size. labels: (N,) int, the component (0..count-1) of each
    point, -1 for points in components that were too small. centroids: (count, 3) metres, each kept
    component's mean point (perception seeds k-means with them).
    """

    count: int
    labels: IndexArray
    centroids: FloatArray


@runtime_checkable
class LabellingCounter(ObjectCounter, Protocol):
    """A counter that also says which point belongs to which object (perception uses it to seed k-means)."""

    def components(self, points_base: FloatArray, config: PerceptionConfig) -> Components: ...


@dataclass(frozen=True)
class GeometricCounter:
    """Connected components of the above-table points on an x-y occupancy grid.

    cell_size_m: grid cell edge, metres (None: the perception voxel size, so each voxel is one cell; the grid
    is anchored at the workspace's minimum corner, like the voxel grid). min_points: the smallest component
    counted, in points of the downsampled cloud, i.e. occupied voxels (None: ``config.min_cluster_points``);
    smaller ones are noise or slivers of occluded objects. min_height_m: a component must reach this far above
    the table (``config.table_height_m``), metres; depth noise lifts scattered table points over the table
    threshold (about 1.5 % of them at 4.5 mm sigma, 0.75 m away), and where they are dense enough to touch on the
    grid they form flat components that no real object makes. connectivity: 1 joins cells sharing an edge, 2
    also those sharing a corner (the default: a thin or oblique object stays one component).
    """

    cell_size_m: float | None = None
    min_points: int | None = None
    min_height_m: float = 0.02
    connectivity: int = 2

    def __post_init__(self) -> None:
        if self.cell_size_m is not None and not self.cell_size_m > 0:
            raise ValueError(f"GeometricCounter: cell_size_m must be > 0, got {self.cell_size_m}")
        if self.min_points is not None and self.min_points < 1:
            raise ValueError(f"GeometricCounter: min_points must be >= 1, got {self.min_points}")
        if self.min_height_m < 0:
            raise ValueError(f"GeometricCounter: min_height_m must be >= 0, got {self.min_height_m}")
        if self.connectivity not in (1, 2):
            raise ValueError(f"GeometricCounter: connectivity must be 1 or 2, got {self.connectivity}")

    def count(self, points_base: FloatArray, frame: RGBDFrame | None, config: PerceptionConfig) -> int:
        """The number of components of at least the minimum size (``frame`` is not used)."""
        return self.components(points_base, config).count

    def components(self, points_base: FloatArray, config: PerceptionConfig) -> Components:
        """Label ``points_base`` (N, 3) by connected footprint component; see ``Components``."""
        pts = np.asarray(points_base, dtype=float)
        n = len(pts)
        if n == 0:
            return Components(0, np.zeros(0, dtype=np.intp), np.zeros((0, 3)))
        cell = config.voxel_size_m if self.cell_size_m is None else self.cell_size_m
        min_points = config.min_cluster_points if self.min_points is None else self.min_points
        ij = np.floor((pts[:, :2] - np.asarray(config.workspace_min[:2])) / cell).astype(np.intp)
        ij -= ij.min(axis=0)
        shape = tuple(ij.max(axis=0) + 1)
        grid = np.zeros(shape, dtype=bool)
        grid[ij[:, 0], ij[:, 1]] = True
        structure = ndimage.generate_binary_structure(2, self.connectivity)
        cell_labels, n_cells = ndimage.label(grid, structure=structure)
        point_labels = cell_labels[ij[:, 0], ij[:, 1]] - 1
        sizes = np.bincount(point_labels, minlength=n_cells)
        tops = np.full(n_cells, -np.inf)
        np.maximum.at(tops, point_labels, pts[:, 2])
        keep = (sizes >= min_points) & (tops >= config.table_height_m + self.min_height_m)
        # Renumber the kept components 0..count-1 in the labelling's (raster) order; the rest become -1.
        new_id = np.where(keep, np.cumsum(keep) - 1, -1)
        labels = new_id[point_labels]
        count = int(keep.sum())
        kept = labels >= 0
        sums = np.stack([np.bincount(labels[kept], weights=pts[kept, a], minlength=count) for a in range(3)], axis=1)
        centroids = sums / sizes[keep][:, None]
        return Components(count, labels, centroids)


@dataclass(frozen=True)
class OracleCounter:
    """The true count, from outside perception: a fixed ``count`` or a callable ``count(frame) -> int``.

    For tests and diagnostics only (e.g. the simulator's number of objects in view); never VOSA's default.
    """

    count_or_fn: int | Callable[[RGBDFrame], int]

    def __post_init__(self) -> None:
        if isinstance(self.count_or_fn, bool) or not (
            callable(self.count_or_fn) or (isinstance(self.count_or_fn, int | np.integer) and self.count_or_fn >= 0)
        ):
            raise ValueError(f"OracleCounter: expected a count >= 0 or a callable, got {self.count_or_fn!r}")

    def count(self, points_base: FloatArray, frame: RGBDFrame, config: PerceptionConfig) -> int:
        """The fixed count, or the callable's answer for ``frame``."""
        k = self.count_or_fn(frame) if callable(self.count_or_fn) else self.count_or_fn
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise ValueError(f"OracleCounter: the count must be an integer >= 0, got {k!r}")
        return int(k)


def make_counter(name: str, **options: object) -> ObjectCounter:
    """The counter called ``name``: "geometric" | "yolo" | "oracle", built with ``options``.

    geometric: ``cell_size_m``, ``min_points``, ``min_height_m``, ``connectivity`` (see ``GeometricCounter``).
    yolo: ``weights_path`` (required, a local .pt / .torchscript / .onnx file), ``confidence``, ``nms_iou``,
    ``merge_iou``, ``input_size`` (see ``vosa.yolo.YoloCounter``). oracle: ``count`` (an int or a callable).
    Raises ValueError naming the allowed names for an unknown name, and for unknown options.
    """
    key = name.strip().lower() if isinstance(name, str) else name
    # The options come from a protocol file, untyped; each constructor checks its values, and a wrong name or
    # type raises the TypeError turned into one ValueError line below.
    try:
        if key == "geometric":
            return GeometricCounter(**options)  # type: ignore[arg-type]
        if key == "yolo":
            from vosa.yolo import YoloCounter

            return YoloCounter(**options)  # type: ignore[arg-type]
        if key == "oracle":
            if set(options) != {"count"}:
                raise ValueError(f"the oracle counter takes one option, count, got {sorted(options)}")
            return OracleCounter(options["count"])  # type: ignore[arg-type]
    except TypeError as exc:
        raise ValueError(f"counter {key!r}: bad options {sorted(options)}: {exc}") from exc
    raise ValueError(f"unknown object counter {name!r}: expected one of {', '.join(COUNTER_NAMES)}")
