"""Run a contract ONNX detector (docs/onnx_contract.md) over images with onnxruntime.

:class:`Detector` preprocesses each image (letterbox or stretch, as the model's metadata says),
runs the model in batches, drops padding slots and low scores, applies class-wise NMS when
the model does not, and maps boxes and centres back to original image pixels.
:func:`detections_frames` turns posed frames into the ``frames`` list of a detections.json.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import defaults
from ..core.errors import ConfigError, InputError
from .contract import ALL_OUTPUTS, INPUT_NAME, ModelError, ModelInfo, check_model, open_session
from .preprocess import Transform, prepare

__all__ = ["Detector", "detections_frames", "nms"]

logger = logging.getLogger(__name__)

SCORE_SLACK = 1e-4
"""A score may exceed 1 by this much (float rounding) before the model is in error."""
_FIXED_LAST = {"boxes": 4, "centers": 2, "rotations": 4, "scales": 3}
_DETECT = defaults("detect")   # Detector's defaults: configs/default.yaml's ``detect`` section


class Detector:
    """A detector model loaded into an onnxruntime session.

    Parameters:
        model_path: the ``.onnx`` file.
        providers: onnxruntime execution providers in order of preference; unavailable ones
            are skipped (with a warning), none available is a ConfigError.
        intra_op_threads: ``SessionOptions.intra_op_num_threads``; 0 = onnxruntime's default.
        batch_size: images per inference call.
        score_threshold: detections with a lower score are dropped (padding slots, score 0,
            are always dropped).
        nms_iou: class-wise NMS IoU, used when the model's metadata says ``nms`` false.
        max_detections: per image, the highest-scoring ones after NMS.

    Raises:
        ConfigError: a bad parameter. ModelError: the model cannot be loaded or breaks the
        contract.
    """

    def __init__(self, model_path: str | Path,
                 providers: Sequence[str] = tuple(_DETECT["providers"]),
                 intra_op_threads: int = _DETECT["intra_op_threads"],
                 batch_size: int = _DETECT["batch_size"],
                 score_threshold: float = _DETECT["score_threshold"],
                 nms_iou: float = _DETECT["nms_iou"],
                 max_detections: int = _DETECT["max_detections"]):
        _check_params(intra_op_threads, batch_size, score_threshold, nms_iou, max_detections)
        self.model_path = str(model_path)
        self.providers = _available(providers)
        self.session = open_session(model_path, self.providers, intra_op_threads)
        self.info: ModelInfo = check_model(self.session, name=self.model_path)
        self.batch_size = 1 if self.info.batch == 1 else int(batch_size)
        self.score_threshold = float(score_threshold)
        self.nms_iou = float(nms_iou)
        self.max_detections = int(max_detections)

    @classmethod
    def from_config(cls, config: Mapping[str, Any], model_path: str | Path | None = None
                    ) -> Detector:
        """Build from the ``detect`` section of the configuration (``model_path`` wins)."""
        path = model_path if model_path is not None else config.get("model")
        if path is None:
            raise ConfigError("detect.model: no ONNX model given")
        keys = ("providers", "intra_op_threads", "batch_size", "score_threshold", "nms_iou",
                "max_detections")
        return cls(path, **{k: config[k] for k in keys if k in config})   # else the defaults

    @property
    def box_kind(self) -> str:
        """``amodal`` or ``modal`` (the ``boxes`` key of a detections.json)."""
        return self.info.box_kind

    def cad_models(self) -> list[dict]:
        """``cad_models`` entries (id, class, code) of the model's CAD code table, or []."""
        codes = self.info.cad_codes
        if codes is None:
            return []
        return [{"id": i, "class": c, "code": v.tolist()}
                for i, c, v in zip(codes.ids, codes.classes, codes.codes)]

    def detect(self, images: Sequence[np.ndarray]) -> list[list[dict]]:
        """Detect objects in each image.

        Parameters:
            images: (h_i, w_i, 3) uint8 RGB arrays; sizes may differ.

        Returns:
            Per image, detections.json detection dicts in original image pixels, by
            descending score: ``class``, ``score``, ``box`` [x0, y0, x1, y1], ``center``
            [x, y], ``rotation`` unit [w, x, y, z] (CAD -> camera), ``scale`` [sx, sy, sz],
            and ``shape_code`` (D,) when the model outputs it.

        Raises:
            InputError: an image is not an (h, w, 3) uint8 array.
            ModelError: the model's outputs break the contract at run time.
        """
        for i, image in enumerate(images):
            _check_image(image, i)
        results: list[list[dict]] = []
        for start in range(0, len(images), self.batch_size):
            results += self._detect_batch(images[start:start + self.batch_size])
        return results

    def _detect_batch(self, images: Sequence[np.ndarray]) -> list[list[dict]]:
        info = self.info
        prepared = [prepare(im, info.input_hw, info.resize, info.mean, info.std,
                            info.pad_value) for im in images]
        batch = np.stack([p[0] for p in prepared])
        try:
            values = self.session.run(list(info.outputs), {INPUT_NAME: batch})
        except Exception as exc:  # noqa: BLE001 -- onnxruntime raises its own types
            text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ModelError(f"{self.model_path}: onnxruntime failed on a batch of "
                             f"{len(images)}: {text}") from None
        outputs = self._check_run(dict(zip(info.outputs, values)), len(images))
        return [self._postprocess({k: v[i] for k, v in outputs.items()}, tf)
                for i, (_, tf) in enumerate(prepared)]

    def _check_run(self, outputs: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
        """Actual output shapes: batch n, one K for all, fixed last dims."""
        k = outputs["scores"].shape[1] if outputs["scores"].ndim == 2 else None
        for name, value in outputs.items():
            rank = len(ALL_OUTPUTS[name][1])
            ok = value.ndim == rank and value.shape[:2] == (n, k)
            if not ok or (name in _FIXED_LAST and value.shape[-1] != _FIXED_LAST[name]):
                raise ModelError(f"{self.model_path}: output '{name}' has run-time shape "
                                 f"{list(value.shape)} for a batch of {n} (K = {k})")
        return outputs

    def _postprocess(self, out: dict[str, np.ndarray], tf: Transform) -> list[dict]:
        """One image's raw outputs (K slots) -> kept detection dicts in image pixels."""
        keep = self._valid(out)
        out = {k: v[keep] for k, v in out.items()}
        if self.info.nms:
            order = np.argsort(-out["scores"], kind="stable")
        else:  # IoU is invariant under the (axis-aligned) transform: NMS in input pixels
            order = nms(out["boxes"], out["scores"], out["classes"], self.nms_iou)
        order = order[: self.max_detections]
        out["boxes"] = tf.boxes_to_image(out["boxes"], clip=self.info.box_kind == "modal")
        out["centers"] = tf.points_to_image(out["centers"])
        return [d for j in order if (d := self._to_dict(out, j)) is not None]

    def _valid(self, out: dict[str, np.ndarray]) -> np.ndarray:
        """(K,) bool: slots above the threshold, score > 0, finite and usable.

        Usable: x0 < x1, y0 < y1, positive scales, a non-zero quaternion. A kept slot with an
        unknown class index or a score above 1 is a broken model (ModelError).
        """
        scores = out["scores"]
        keep = (scores > 0) & (scores >= self.score_threshold)
        for name in ("boxes", "centers", "rotations", "scales", "shape_codes"):
            if name in out:
                keep &= np.isfinite(out[name]).all(axis=-1)
        b = out["boxes"]
        keep &= (b[:, 0] < b[:, 2]) & (b[:, 1] < b[:, 3]) & (out["scales"] > 0).all(axis=-1)
        keep &= np.linalg.norm(out["rotations"].astype(float), axis=-1) > 1e-6
        cls = out["classes"][keep]
        n = len(self.info.classes)
        if cls.size and (cls.min() < 0 or cls.max() >= n):
            bad = int(cls[(cls < 0) | (cls >= n)][0])
            raise ModelError(f"{self.model_path}: output 'classes' holds index {bad} on a "
                             f"kept detection, the model has {n} classes")
        if scores[keep].size and scores[keep].max() > 1.0 + SCORE_SLACK:
            raise ModelError(f"{self.model_path}: output 'scores' holds "
                             f"{float(scores[keep].max()):.6g}, expected scores in [0, 1]")
        return keep

    def _to_dict(self, out: dict[str, np.ndarray], j: int) -> dict | None:
        """Detection ``j`` as a detections.json dict; None when it cannot be one."""
        box, q, s = out["boxes"][j], out["rotations"][j].astype(float), out["scales"][j]
        if not (box[0] < box[2] and box[1] < box[3]):  # a modal box outside the image
            return None
        norm = float(np.linalg.norm(q))
        det = {"class": self.info.classes[int(out["classes"][j])],
               "score": float(min(1.0, out["scores"][j])),
               "box": [float(v) for v in box], "center": [float(v) for v in out["centers"][j]],
               "rotation": [float(v) for v in q / norm], "scale": [float(v) for v in s]}
        if "shape_codes" in out:
            det["shape_code"] = [float(v) for v in out["shape_codes"][j]]
        return det


def nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou: float) -> np.ndarray:
    """Greedy class-wise non-maximum suppression.

    Parameters:
        boxes: (M, 4) xyxy. scores: (M,). classes: (M,) integer labels.
        iou: a box is suppressed by a higher-scoring box of the same class with IoU > ``iou``.

    Returns:
        (k,) int indices of the kept boxes, by descending score (ties: lower index first).
    """
    order = np.argsort(-np.asarray(scores), kind="stable")
    keep: list[int] = []
    for c in np.unique(classes):
        idx = order[classes[order] == c]
        keep += _nms_one_class(boxes[idx], iou, idx)
    keep_arr = np.asarray(keep, dtype=int)
    return keep_arr[np.argsort(-np.asarray(scores)[keep_arr], kind="stable")] if keep else \
        keep_arr


def _nms_one_class(boxes: np.ndarray, iou: float, idx: np.ndarray) -> list[int]:
    """Greedy NMS of (m, 4) boxes already sorted by descending score; returns kept idx."""
    alive = np.ones(len(boxes), dtype=bool)
    kept = []
    for i in range(len(boxes)):
        if not alive[i]:
            continue
        kept.append(int(idx[i]))
        alive[i + 1:] &= _iou(boxes[i], boxes[i + 1:]) <= iou
    return kept


def _iou(box: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(m,) IoU of one (4,) xyxy box with (m, 4) boxes."""
    lo = np.maximum(box[:2], others[:, :2])
    hi = np.minimum(box[2:], others[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=1)
    area = np.prod(box[2:] - box[:2])
    areas = np.prod(others[:, 2:] - others[:, :2], axis=1)
    union = area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def detections_frames(detector: Detector, frames: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Run ``detector`` on posed frames; the ``frames`` list of a detections.json.

    Parameters:
        frames: records with ``index``, ``image`` ((h, w, 3) uint8 RGB), ``K`` (3, 3), exactly
            one of ``camera_to_world`` / ``world_to_camera`` (4, 4), optional ``width``,
            ``height`` (must match the image), ``image_name`` (written as ``image``), ``time``.

    Returns:
        One dict per frame, in the given order: index, [time], [image], width, height, K,
        the pose, detections (see :meth:`Detector.detect`).

    Raises:
        InputError: a record lacks a key or its size disagrees with its image.
    """
    heads = [_frame_head(rec, i) for i, rec in enumerate(frames)]
    dets = detector.detect([rec["image"] for rec in frames])
    return [{**head, "detections": d} for head, d in zip(heads, dets)]


def _frame_head(rec: Mapping[str, Any], i: int) -> dict:
    """The frame keys of one record, numpy converted to lists."""
    path = f"frames[{i}]"
    for key in ("index", "image", "K"):
        if key not in rec:
            raise InputError(None, f"{path}.{key}", f"a frame record with '{key}'")
    _check_image(rec["image"], i, path=f"{path}.image")
    h, w = rec["image"].shape[:2]
    head: dict[str, Any] = {"index": int(rec["index"])}
    if rec.get("time") is not None:
        head["time"] = float(rec["time"])
    if rec.get("image_name") is not None:
        head["image"] = str(rec["image_name"])
    for key, size in (("width", w), ("height", h)):
        if rec.get(key) is not None and int(rec[key]) != size:
            raise InputError(None, f"{path}.{key}", f"{size} (the image's {key})", rec[key])
    head.update(width=int(w), height=int(h), K=np.asarray(rec["K"], dtype=float).tolist())
    poses = [k for k in ("camera_to_world", "world_to_camera") if rec.get(k) is not None]
    if len(poses) != 1:
        raise InputError(None, f"{path}.camera_to_world", "exactly one of 'camera_to_world' "
                         "or 'world_to_camera'", "both" if poses else "neither")
    head[poses[0]] = np.asarray(rec[poses[0]], dtype=float).tolist()
    return head


def _check_image(image: object, i: int, path: str | None = None) -> None:
    ok = isinstance(image, np.ndarray) and image.dtype == np.uint8
    ok = ok and image.ndim == 3 and image.shape[2] == 3 and min(image.shape[:2]) >= 1
    if not ok:
        got = (f"{image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
               else type(image).__name__)
        raise InputError(None, path or f"images[{i}]", "an (h, w, 3) uint8 RGB array", got)


def _check_params(threads: int, batch: int, score: float, iou: float, max_det: int) -> None:
    checks = (("intra_op_threads", threads, _is_int(threads) and threads >= 0, "an integer >= 0"),
              ("batch_size", batch, _is_int(batch) and batch >= 1, "an integer >= 1"),
              ("score_threshold", score, _is_real(score) and 0 <= score <= 1, "a number in [0, 1]"),
              ("nms_iou", iou, _is_real(iou) and 0 < iou <= 1, "a number in (0, 1]"),
              ("max_detections", max_det, _is_int(max_det) and max_det >= 1, "an integer >= 1"))
    for key, value, ok, what in checks:
        if not ok:
            raise ConfigError(f"detect.{key}: expected {what}, got {value!r}")


def _available(providers: Sequence[str]) -> list[str]:
    """The requested providers onnxruntime has, in order; ConfigError when none."""
    import onnxruntime as ort

    if isinstance(providers, str) or not providers:
        raise ConfigError(f"detect.providers: expected a non-empty list of onnxruntime "
                          f"execution providers, got {providers!r}")
    have = ort.get_available_providers()
    chosen = [p for p in providers if p in have]
    if not chosen:
        raise ConfigError(f"detect.providers: none of {list(providers)} is available "
                          f"(onnxruntime has {have})")
    if len(chosen) < len(providers):
        logger.warning("onnxruntime lacks %s; using %s",
                       [p for p in providers if p not in have], chosen)
    return chosen


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: object) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) \
        and np.isfinite(v)
