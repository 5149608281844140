"""YOLOv5 counting: our decoding, NMS through OpenCV, the letterbox, loading .onnx and TorchScript models that
the tests build and export themselves, and the errors for missing, corrupt or unusable weights."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vosa.camera import CameraIntrinsics, RGBDFrame
from vosa.counting import make_counter
from vosa.perception import PerceptionConfig
from vosa.yolo import WeightsError, YoloCounter, YoloUnavailableError, decode, letterbox, nms

CONFIG = PerceptionConfig()
# OpenCV compares the IoU in float32.
IOU_TOLERANCE = 1e-6


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) intersection over union of x1, y1, x2, y2 boxes (degenerate boxes give 0)."""
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def row(cx: float, cy: float, w: float, h: float, obj: float, cls: list[float]) -> list[float]:
    return [cx, cy, w, h, obj, *cls]


# Planted raw predictions (N, 5 + 3): three objects. Object A is predicted four times (near-identical boxes, one
# of them as another class), object B twice, object C once; plus candidates below the thresholds.
PLANTED = np.array([
    row(100, 100, 50, 50, 0.90, [0.9, 0.1, 0.0]),   # A, best
    row(103, 101, 50, 52, 0.80, [0.8, 0.1, 0.0]),   # A, same class, IoU ~0.88 -> NMS
    row(101, 100, 50, 50, 0.85, [0.1, 0.7, 0.0]),   # A as class 1, IoU ~0.96 with the best -> merged
    row(110, 105, 56, 50, 0.60, [0.9, 0.0, 0.0]),   # A, same class, IoU ~0.6 -> NMS
    row(400, 300, 60, 80, 0.70, [0.1, 0.1, 0.9]),   # B
    row(405, 310, 60, 80, 0.50, [0.1, 0.1, 0.8]),   # B again -> NMS
    row(250, 420, 40, 40, 0.50, [0.5, 0.0, 0.0]),   # C: score exactly 0.25 -> kept
    row(500, 100, 40, 40, 0.50, [0.49, 0.0, 0.0]),  # score 0.245 -> dropped
    row(600, 500, 40, 40, 0.20, [1.0, 0.0, 0.0]),   # objectness below 0.25 -> dropped
], dtype=np.float32)


def test_decode_counts_planted_objects() -> None:
    det = decode(PLANTED[None])
    assert len(det) == 3
    centres = (det.boxes[:, :2] + det.boxes[:, 2:]) / 2
    assert np.allclose(sorted(map(tuple, centres)), [(100, 100), (250, 420), (400, 300)])
    assert np.allclose(sorted(det.scores), sorted([0.81, 0.63, 0.25]), atol=1e-6)


def test_confidence_threshold_and_merging_are_configurable() -> None:
    assert len(decode(PLANTED, confidence=0.2)) == 4  # the 0.245 box now counts
    assert len(decode(PLANTED, confidence=0.7)) == 1
    # Without the class-agnostic merge, A's class-1 duplicate survives per-class NMS.
    assert len(decode(PLANTED, merge_iou=1.0)) == 4
    # A looser NMS keeps A's 0.6-IoU duplicate and B's second box.
    assert len(decode(PLANTED, nms_iou=0.95, merge_iou=1.0)) == 7


def test_decode_rejects_other_shapes() -> None:
    with pytest.raises(ValueError, match="5 \\+ classes"):
        decode(np.zeros((1, 10, 5)))
    with pytest.raises(ValueError, match="5 \\+ classes"):
        decode(np.zeros((2, 10, 9)))
    assert len(decode(np.zeros((1, 0, 85)))) == 0


def test_box_iou_known_values() -> None:
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30], [3, 3, 3, 8]])
    assert np.allclose(box_iou(a, b), [[1.0, 50 / 150, 0.0, 0.0]])


boxes_strategy = st.lists(
    st.tuples(st.floats(0, 500), st.floats(0, 500), st.floats(1, 200), st.floats(1, 200), st.floats(0.01, 1)),
    min_size=0, max_size=40,
)


@settings(max_examples=80, deadline=None)
@given(raw=boxes_strategy, threshold=st.floats(0.05, 0.95))
def test_nms_properties(raw: list[tuple[float, ...]], threshold: float) -> None:
    arr = np.array(raw, dtype=float).reshape(-1, 5)
    boxes = np.column_stack([arr[:, 0], arr[:, 1], arr[:, 0] + arr[:, 2], arr[:, 1] + arr[:, 3]])
    # nms ranks the scores in float32 (OpenCV's): 0.01 and 0.010000000000000002 are one score, a tie.
    scores = arr[:, 4].astype(np.float32)
    keep = nms(boxes, scores, threshold)
    kept = boxes[keep]
    iou = box_iou(kept, kept)
    np.fill_diagonal(iou, 0.0)
    # No two kept boxes overlap by more than the threshold...
    assert np.all(iou <= threshold + IOU_TOLERANCE)
    # ...every dropped box overlaps a kept box that scores at least as high, by more than the threshold...
    dropped = np.setdiff1d(np.arange(len(boxes)), keep)
    for d in dropped:
        ious = box_iou(boxes[d], kept)[0]
        # Scores compared as nms compares them, in float32 (0.01 and 0.010000000000000002 are one score there).
        kept_scores, score = scores[keep].astype(np.float32), np.float32(scores[d])
        assert np.any((ious > threshold - IOU_TOLERANCE) & (kept_scores >= score))
    # ...and the kept ones come best first.
    assert np.all(np.diff(scores[keep].astype(np.float32)) <= 0)


def test_nms_per_class_never_suppresses_across_classes() -> None:
    # Identical boxes, two classes: both stay per class, one across classes. The first pair starts left of and
    # above the image, where OpenCV's own batched NMS (its class shift is the largest coordinate) drops one.
    boxes = np.array([[-100, -100, 50, 50], [-100, -100, 50, 50], [10, 10, 30, 30], [10, 10, 30, 30]], dtype=float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    classes = np.array([0, 1, 1, 0])
    assert nms(boxes, scores, 0.2, classes).tolist() == [0, 1, 2, 3]
    assert nms(boxes, scores, 0.2).tolist() == [0, 2]
    # Within a class it suppresses as usual.
    assert nms(boxes, scores, 0.2, np.array([0, 0, 1, 1])).tolist() == [0, 2]
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.5).shape == (0,)


@settings(max_examples=50, deadline=None)
@given(h=st.integers(16, 800), w=st.integers(16, 800), size=st.sampled_from([320, 640]))
def test_letterbox_maps_pixels_like_yolov5(h: int, w: int, size: int) -> None:
    img = np.zeros((h, w, 3), np.uint8)
    out, scale, (pad_x, pad_y) = letterbox(img, size)
    assert out.shape == (size, size, 3)
    assert scale == pytest.approx(min(size / h, size / w))
    # The image fills the square's longer side; the rest is grey 114, split evenly (within a pixel).
    new_w, new_h = round(w * scale), round(h * scale)
    assert new_w == size or new_h == size
    assert abs(pad_x - (size - new_w) / 2) <= 0.5 and abs(pad_y - (size - new_h) / 2) <= 0.5
    if pad_y >= 1:
        assert np.all(out[0] == 114) and np.all(out[int(pad_y) + new_h // 2] == 0)


def test_missing_weights_name_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "yolov5s.onnx"
    with pytest.raises(WeightsError, match=r"yolov5s\.onnx' not found"):
        YoloCounter(missing)
    with pytest.raises(WeightsError, match="not found"):
        make_counter("yolo", weights_path=missing)


def test_unknown_suffix(tmp_path: Path) -> None:
    path = tmp_path / "model.tflite"
    path.write_bytes(b"x")
    with pytest.raises(WeightsError, match=r"unknown file type '\.tflite'"):
        YoloCounter(path)


def test_corrupt_onnx(tmp_path: Path) -> None:
    path = tmp_path / "broken.onnx"
    path.write_bytes(b"this is not a protobuf" * 10)
    with pytest.raises(WeightsError, match=r"broken\.onnx'.*cannot read it as ONNX") as info:
        YoloCounter(path)
    assert "\n" not in str(info.value)


def test_missing_torch_gives_the_install_hint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "yolov5s.pt"
    path.write_bytes(b"whatever")
    # A None entry makes "import torch" raise ImportError, as on a machine without torch.
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(YoloUnavailableError, match=r"pip install 'vosa-study\[yolo\]'"):
        YoloCounter(path)


# ----- models built and exported by the tests themselves (need torch) -----


def _tiny():
    """The tiny torch models, or a clean skip where torch is not installed."""
    pytest.importorskip("torch")
    from tests.vosa_perception import tiny_models

    return tiny_models


def export_both(module: object, directory: Path, name: str) -> tuple[Path, Path]:
    import torch

    example = torch.zeros(1, 3, 640, 640)
    onnx_path, ts_path = directory / f"{name}.onnx", directory / f"{name}.pt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # The TorchScript-based exporter: the dynamo one needs onnxscript, which is not a dependency.
        torch.onnx.export(module, example, str(onnx_path), dynamo=False, input_names=["images"],
                          output_names=["output0"])
        torch.jit.trace(module, example).save(str(ts_path))
    return onnx_path, ts_path


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> dict[str, Path]:
    """The exported test models, built once per test run: under pytest-xdist the workers share one folder and a
    lock, since the first ONNX export alone takes seconds."""
    tiny = _tiny()
    import torch
    from filelock import FileLock  # a dependency of torch

    base = tmp_path_factory.getbasetemp()
    root = base if worker_id == "master" else base.parent
    directory = root / "vosa_yolo_models"
    paths = {"planted_onnx": directory / "planted.onnx", "planted_ts": directory / "planted.pt",
             "cells_onnx": directory / "cells.onnx", "cells_ts": directory / "cells.pt",
             "pickled": directory / "pickled.pth"}
    with FileLock(str(root / "vosa_yolo_models.lock")):
        if not (directory / "done").exists():
            directory.mkdir(exist_ok=True)
            export_both(tiny.Planted(PLANTED).eval(), directory, "planted")
            export_both(tiny.CellDetector().eval(), directory, "cells")
            torch.save({"model": tiny.Planted(PLANTED)}, str(paths["pickled"]))
            (directory / "done").touch()
    return paths


def frame_of(rgb: np.ndarray) -> RGBDFrame:
    h, w = rgb.shape[:2]
    return RGBDFrame(rgb=rgb, depth=np.zeros((h, w), np.float32), intrinsics=CameraIntrinsics.d435i_color(w, h),
                     base_T_camera=np.eye(4))


@pytest.mark.yolo
@pytest.mark.slow
def test_planted_model_counts_through_both_backends(models: dict[str, Path]) -> None:
    frame = frame_of(np.zeros((480, 640, 3), np.uint8))
    onnx = YoloCounter(models["planted_onnx"])
    torchscript = YoloCounter(models["planted_ts"])
    assert (onnx.backend, torchscript.backend) == ("onnx", "torch")
    assert onnx.count(np.zeros((0, 3)), frame, CONFIG) == 3
    assert torchscript.count(np.zeros((0, 3)), frame, CONFIG) == 3
    assert np.allclose(onnx.raw_prediction(frame.rgb), PLANTED, atol=1e-6)
    assert np.allclose(torchscript.raw_prediction(frame.rgb), PLANTED, atol=1e-6)
    # The confidence reaches the decoding.
    assert YoloCounter(models["planted_onnx"], confidence=0.7).count(np.zeros((0, 3)), frame, CONFIG) == 1


@pytest.mark.yolo
@pytest.mark.slow
def test_pickled_module_checkpoint_loads(models: dict[str, Path]) -> None:
    counter = make_counter("yolo", weights_path=models["pickled"])
    assert counter.count(np.zeros((0, 3)), frame_of(np.zeros((480, 640, 3), np.uint8)), CONFIG) == 3


@pytest.mark.yolo
@pytest.mark.slow
@pytest.mark.parametrize("key", ["cells_onnx", "cells_ts"])
def test_cell_detector_finds_white_squares_in_original_pixels(models: dict[str, Path], key: str) -> None:
    rgb = np.zeros((480, 640, 3), np.uint8)
    # Two 64 px white squares; on the 640x640 letterboxed input (80 px of grey above) they cover 2 x 2 cells.
    squares = [(96, 48), (416, 304)]
    for u, v in squares:
        rgb[v:v + 64, u:u + 64] = 255
    counter = YoloCounter(models[key])
    det = counter.detect(rgb)
    assert counter.count(np.zeros((0, 3)), frame_of(rgb), CONFIG) == len(det) == 2
    centres = sorted(map(tuple, (det.boxes[:, :2] + det.boxes[:, 2:]) / 2))
    # Each detection's box belongs to one of the square's cells: its centre within 16 px of the square's, once
    # mapped back through the letterbox (a box clipped at the image edge moves its centre further).
    for (u, v), (cu, cv) in zip(squares, centres, strict=True):
        assert abs(cu - (u + 32)) <= 16 + 1e-6
        assert abs(cv - (v + 32)) <= 16 + 1e-6 or cv < 80
    # A blank image: nothing.
    assert len(counter.detect(np.zeros((480, 640, 3), np.uint8))) == 0


@pytest.mark.yolo
@pytest.mark.slow
def test_corrupt_torch_file(tmp_path: Path) -> None:
    _tiny()
    path = tmp_path / "broken.pt"
    path.write_bytes(b"\x00\x01garbage" * 50)
    with pytest.raises(WeightsError, match=r"broken\.pt'.*torch cannot read it") as info:
        YoloCounter(path)
    assert "\n" not in str(info.value)


@pytest.mark.yolo
@pytest.mark.slow
def test_model_with_the_wrong_output_shape(tmp_path: Path) -> None:
    tiny = _tiny()
    import torch

    path = tmp_path / "wrong.pt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.jit.trace(tiny.WrongShape().eval(), torch.zeros(1, 3, 64, 64)).save(str(path))
    counter = YoloCounter(path)
    with pytest.raises(WeightsError, match=r"outputs shape \(3,\)|outputs shape \(1, 3\)"):
        counter.count(np.zeros((0, 3)), frame_of(np.zeros((480, 640, 3), np.uint8)), CONFIG)


@pytest.mark.yolo
@pytest.mark.slow
def test_torch_file_without_a_module(tmp_path: Path) -> None:
    # A checkpoint of weights alone (a state dict), or one whose "model" is not an nn.Module, cannot count.
    _tiny()
    import torch

    weights_only, no_module = tmp_path / "state.pt", tmp_path / "odd.pt"
    torch.save({"layer.weight": torch.zeros(3)}, str(weights_only))
    torch.save({"model": [1, 2, 3]}, str(no_module))
    with pytest.raises(WeightsError, match=r"state\.pt'.*holds a dict, not a model"):
        YoloCounter(weights_only)
    with pytest.raises(WeightsError, match=r"odd\.pt'.*holds a list, not a model"):
        YoloCounter(no_module)
