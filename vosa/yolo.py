"""Counting objects with a YOLOv5 detector, the paper's choice of k (design 1.2).

The model is a local file the user gives; nothing is ever downloaded:

- ``.onnx``: loaded with OpenCV's DNN module (``cv2.dnn.readNetFromONNX``), so it needs no torch; the model
  must take a fixed (1, 3, S, S) input with S = ``input_size`` (YOLOv5's ``export.py --include onnx``).
- ``.torchscript`` / ``.pt`` / ``.pth``: loaded with torch (imported only then). ``torch.jit.load`` first: a
  TorchScript file, as YOLOv5's ``export.py --include torchscript`` writes it. When the file is not TorchScript,
  ``torch.load(weights_only=False)`` of a whole pickled ``nn.Module`` (or a checkpoint dict holding one under
  "model", as YOLOv5's training writes it); unpickling needs the classes importable (for YOLOv5's own
  checkpoints, its ``models`` package) and runs the file's code, so load only files you trust. Export to
  TorchScript or ONNX to avoid both.

The model's output is YOLOv5's raw prediction, (1, N, 5 + C): box centre x, centre y, width, height (pixels
of the letterboxed input), objectness, then C class scores (all after the sigmoid). Decoding is ours, NMS OpenCV's,
as YOLOv5's ``non_max_suppression`` does them with its defaults: candidates with objectness above the
confidence threshold, score = objectness x best class score, kept when score >= ``confidence`` (0.25, no class
filter), greedy per-class NMS at IoU ``nms_iou`` (0.45), at most 300 boxes. The authors then merged
near-duplicates (IoU > 0.9) regardless of class; so do we (``merge_iou``), so that one object detected as two
classes counts once. The count is the number of boxes left.

Preprocessing is YOLOv5's letterbox: resize keeping the aspect ratio so the longer side is ``input_size``, pad
to a square with grey (114), RGB, scaled to [0, 1], NCHW float32.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import numpy.typing as npt

from vosa.arrays import Float32Array, FloatArray, IndexArray, RGBImage
from vosa.camera import RGBDFrame

if TYPE_CHECKING:
    import torch

    from vosa.perception import PerceptionConfig

TORCH_SUFFIXES = (".pt", ".pth", ".torchscript")
ONNX_SUFFIXES = (".onnx",)
TORCH_HINT = "pip install 'vosa-study[yolo]'"
MAX_DETECTIONS = 300


class WeightsError(ValueError):
    """The YOLO weights file is missing, unreadable or not a YOLOv5-style model (one line, names the file)."""


class YoloUnavailableError(ImportError):
    """A ``.pt`` model was given but torch is not installed; the message says how to install it."""


@dataclass(frozen=True, eq=False)
class Detections:
    """Boxes kept after NMS and merging, in the original image's pixels.

    boxes: (M, 4) x1, y1, x2, y2. scores: (M,) objectness x class score. classes: (M,) class index.
    """

    boxes: FloatArray
    scores: FloatArray
    classes: IndexArray

    def __len__(self) -> int:
        return len(self.scores)


def letterbox(rgb: RGBImage, size: int = 640, color: int = 114) -> tuple[RGBImage, float, tuple[float, float]]:
    """YOLOv5's letterbox to a ``size`` x ``size`` square: (image, scale, (pad_x, pad_y)) in pixels.

    A pixel (u, v) of ``rgb`` lands at (u * scale + pad_x, v * scale + pad_y) in the returned image.
    """
    h, w = int(rgb.shape[0]), int(rgb.shape[1])
    scale = min(size / h, size / w)
    new_w, new_h = round(w * scale), round(h * scale)
    pad_x, pad_y = (size - new_w) / 2.0, (size - new_h) / 2.0
    img = rgb if (new_w, new_h) == (w, h) else cv2.resize(rgb, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    top, bottom = round(pad_y - 0.1), round(pad_y + 0.1)
    left, right = round(pad_x - 0.1), round(pad_x + 0.1)
    img = cv2.copyMakeBorder(img, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(color, color, color))
    return np.asarray(img, dtype=np.uint8), scale, (float(left), float(top))


def nms(
    boxes: FloatArray, scores: npt.ArrayLike, iou_threshold: float,
    classes: IndexArray | None = None,
) -> IndexArray:
    """Greedy non-maximum suppression by OpenCV: indices of the kept boxes, best score first.

    boxes: (N, 4) x1, y1, x2, y2 pixels. A box is dropped when its IoU with a better-scoring kept box is above
    ``iou_threshold`` (as torchvision.ops.nms, which YOLOv5 uses); ties in score keep the earlier box first.
    classes: (N,) class ids: suppression only within a class; None: across all. OpenCV (``cv2.dnn.NMSBoxes``)
    compares the IoU in float32, and a box whose score is 0 never counts.
    ``benchmarks/bench_perception_libs.py`` times it against the hand-written loop it replaced: the same boxes
    kept, 0.13 ms against 0.31 ms for a few hundred candidates (a loaded machine).
    """
    xyxy = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if not len(xyxy):
        return np.zeros(0, dtype=np.intp)
    xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    if classes is not None:
        # Per class in one call: each class moved past every other's boxes (torchvision's batched_nms). Not
        # cv2.dnn.NMSBoxesBatched: its shift is the largest coordinate, too short when a box starts left of or
        # above the image (negative x1 or y1), so it suppresses boxes of different classes.
        span = float(xyxy.max() - xyxy.min()) + 1.0
        xywh[:, :2] += (np.asarray(classes, dtype=np.float64) * span)[:, None]
    conf = np.asarray(scores, dtype=np.float32).reshape(-1)
    # OpenCV's stubs say sequences; its binding takes the (N, 4) and (N,) arrays as they are, without a copy.
    kept = cv2.dnn.NMSBoxes(xywh, conf, 0.0, iou_threshold)  # type: ignore[arg-type]
    return np.asarray(kept, dtype=np.intp).reshape(-1)


def decode(
    prediction: npt.ArrayLike,
    confidence: float = 0.25,
    nms_iou: float = 0.45,
    merge_iou: float = 0.9,
    max_detections: int = MAX_DETECTIONS,
) -> Detections:
    """Boxes from a YOLOv5 raw prediction (1, N, 5 + C) or (N, 5 + C), in the model input's pixels.

    See the module docstring for the rule. Raises ValueError for an array that is not shaped like that.
    """
    pred = np.asarray(prediction, dtype=np.float32)
    if pred.ndim == 3 and pred.shape[0] == 1:
        pred = pred[0]
    if pred.ndim != 2 or pred.shape[1] < 6:
        raise ValueError(f"expected a YOLOv5 output of shape (1, N, 5 + classes), got {np.shape(prediction)}")
    cand = pred[pred[:, 4] > confidence]
    cls_scores = cand[:, 5:] * cand[:, 4:5]
    classes = np.argmax(cls_scores, axis=1)
    scores = cls_scores[np.arange(len(cand)), classes]
    good = scores >= confidence
    cand, classes, scores = cand[good], classes[good], scores[good]
    xy, wh = cand[:, 0:2].astype(float), cand[:, 2:4].astype(float)
    boxes = np.concatenate([xy - wh / 2.0, xy + wh / 2.0], axis=1)
    kept = nms(boxes, scores, nms_iou, classes)[:max_detections]
    boxes, scores, classes = boxes[kept], scores[kept], classes[kept]
    if len(kept) > 1:
        merged = nms(boxes, scores, merge_iou)
        boxes, scores, classes = boxes[merged], scores[merged], classes[merged]
    return Detections(boxes=boxes, scores=scores.astype(float), classes=classes.astype(np.intp))


class YoloCounter:
    """k = the number of YOLOv5 detections in the frame's colour image (design 1.2; see the module docstring).

    weights_path: a local ``.onnx`` (OpenCV DNN) or ``.torchscript`` / ``.pt`` / ``.pth`` (torch) file.
    confidence: the score threshold (design 1.2: 0.25; the authors' code used 0.2). nms_iou: per-class NMS IoU.
    merge_iou: class-agnostic duplicate merge IoU. input_size: the square input side, pixels (640 for yolov5s).
    The model is loaded here, so a bad file fails at construction with ``WeightsError``; a ``.pt`` without
    torch installed raises ``YoloUnavailableError``.
    """

    def __init__(
        self,
        weights_path: str | Path,
        confidence: float = 0.25,
        nms_iou: float = 0.45,
        merge_iou: float = 0.9,
        input_size: int = 640,
    ) -> None:
        if not 0 <= confidence <= 1 or not 0 < nms_iou <= 1 or not 0 < merge_iou <= 1:
            raise ValueError("YoloCounter: confidence must be in [0, 1], nms_iou and merge_iou in (0, 1]")
        if input_size < 32 or input_size % 32:
            raise ValueError(f"YoloCounter: input_size must be a positive multiple of 32, got {input_size}")
        self.weights_path = Path(weights_path)
        self.confidence, self.nms_iou, self.merge_iou = float(confidence), float(nms_iou), float(merge_iou)
        self.input_size = int(input_size)
        path = self.weights_path
        if not path.is_file():
            raise WeightsError(f"YOLO weights {str(path)!r} not found (give a local .onnx or .pt file; "
                               "nothing is downloaded)")
        suffix = path.suffix.lower()
        self._net: cv2.dnn.Net | None = None
        self._module: torch.nn.Module | None = None
        if suffix in ONNX_SUFFIXES:
            self.backend = "onnx"
            self._net = _load_onnx(path)
        elif suffix in TORCH_SUFFIXES:
            self.backend = "torch"
            self._module = _load_torch(path)
        else:
            raise WeightsError(f"YOLO weights {str(path)!r}: unknown file type {suffix!r}, expected one of "
                               f"{', '.join(ONNX_SUFFIXES + TORCH_SUFFIXES)}")

    def __repr__(self) -> str:
        return f"YoloCounter({str(self.weights_path)!r}, confidence={self.confidence}, backend={self.backend!r})"

    def raw_prediction(self, rgb: RGBImage) -> Float32Array:
        """The model's raw output (N, 5 + C) for an (H, W, 3) uint8 RGB image, in letterboxed-input pixels."""
        img, _, _ = letterbox(np.ascontiguousarray(rgb), self.input_size)
        blob = np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)
        if self._net is not None:
            self._net.setInput(blob)
            try:
                out = np.asarray(self._net.forward(), dtype=np.float32)
            except cv2.error as exc:
                raise WeightsError(f"YOLO weights {str(self.weights_path)!r}: OpenCV could not run the model on a "
                                   f"{blob.shape} input: {_first_line(exc)}") from exc
        else:
            import torch

            assert self._module is not None  # the constructor loads one of the two
            with torch.inference_mode():
                result = self._module(torch.from_numpy(blob))
            if isinstance(result, list | tuple):
                result = result[0]
            out = np.asarray(result.detach().cpu().numpy(), dtype=np.float32)
        if out.ndim == 3 and out.shape[0] == 1:
            out = out[0]
        if out.ndim != 2 or out.shape[1] < 6:
            raise WeightsError(f"YOLO weights {str(self.weights_path)!r}: the model outputs shape {out.shape}, "
                               "not a YOLOv5 prediction (1, N, 5 + classes)")
        return out

    def detect(self, rgb: RGBImage) -> Detections:
        """Detections in an (H, W, 3) uint8 RGB image, boxes in its pixels."""
        h, w = int(rgb.shape[0]), int(rgb.shape[1])
        _, scale, (pad_x, pad_y) = letterbox(np.zeros((h, w, 3), np.uint8), self.input_size)
        det = decode(self.raw_prediction(rgb), self.confidence, self.nms_iou, self.merge_iou)
        boxes = (det.boxes - np.array([pad_x, pad_y, pad_x, pad_y])) / scale
        boxes = np.clip(boxes, 0, [w, h, w, h])
        return Detections(boxes=boxes, scores=det.scores, classes=det.classes)

    def count(self, points_base: FloatArray, frame: RGBDFrame, config: PerceptionConfig) -> int:
        """The number of detections in ``frame.rgb`` (``points_base`` and ``config`` are not used)."""
        det = decode(self.raw_prediction(frame.rgb), self.confidence, self.nms_iou, self.merge_iou)
        return len(det)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[-1].strip() if text else type(exc).__name__


def _load_onnx(path: Path) -> cv2.dnn.Net:
    try:
        return cv2.dnn.readNetFromONNX(str(path))
    except cv2.error as exc:
        raise WeightsError(f"YOLO weights {str(path)!r}: OpenCV cannot read it as ONNX: {_first_line(exc)}") from exc


def _load_torch(path: Path) -> torch.nn.Module:
    try:
        import torch
    except ImportError as exc:
        raise YoloUnavailableError(f"YOLO weights {str(path)!r} need torch, which is not installed: "
                                   f"{TORCH_HINT} (or export the model to .onnx)") from exc
    # Corrupt or foreign files raise many exception types from both loaders; each becomes one WeightsError line.
    try:
        with warnings.catch_warnings():
            # torch 2.9+ flags TorchScript as deprecated, but it is what YOLOv5's export writes; say nothing.
            warnings.simplefilter("ignore", DeprecationWarning)
            model = torch.jit.load(str(path), map_location="cpu")  # type: ignore[no-untyped-call]  # unannotated in torch
    except Exception as jit_exc:
        try:
            model = torch.load(str(path), map_location="cpu", weights_only=False)
        except Exception as exc:
            raise WeightsError(f"YOLO weights {str(path)!r}: torch cannot read it as TorchScript "
                               f"({_first_line(jit_exc)}) nor as a pickled module ({_first_line(exc)})") from exc
    if isinstance(model, dict) and "model" in model:
        model = model["model"]
    if not isinstance(model, torch.nn.Module):
        raise WeightsError(f"YOLO weights {str(path)!r}: holds a {type(model).__name__}, not a model")
    return model.float().eval()
