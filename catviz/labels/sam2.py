"""``grounded-sam2`` backend: GroundingDINO boxes + trajectory points condition SAM 2 video.

Paper Sec. III-A. On a fresh proposal, GroundingDINO
(``transformers.GroundingDinoForObjectDetection``) finds boxes for the text prompts of
traversable ground; the boxes that contain a trajectory seed point are merged into one
box (SAM 2 takes one box per object), and together with positive point prompts sampled
along the visible projected path (:class:`catviz.labels.seeds.Seeds.points`) they
condition SAM 2 (``transformers.Sam2VideoModel``) on that frame. Following frames are
streamed into the same SAM 2 video session, whose memory propagates the mask.

Confidence = SAM 2's predicted IoU for the mask it output (the IoU head of the mask
decoder, read with a forward hook because the video output does not return it; with
multimask output SAM 2 keeps the mask of highest predicted IoU, so the maximum is it).

No torchvision here, so the transformers image processors of both models do not load:
images are preprocessed by hand exactly as they do (SAM 2: squash to the model's square
``image_size``, ImageNet mean/std; GroundingDINO: shorter side to ``detector_size``
capped at 1333, ImageNet mean/std) and point/box coordinates are scaled to SAM 2's
square input. The GroundingDINO tokenizer (BERT) comes from the detector folder.

Memory: the session keeps only the last :data:`KEEP_FRAMES` frames and their outputs
(SAM 2 attends to at most 7 mask memories and 16 object pointers), so memory stays flat
over a long recording.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F

from catviz.core.errors import CatvizError
from catviz.labels.interface import LabelInput, Step, enforce_seeds
from catviz.labels.propagate import Propagation
from catviz.perception.hub import load_frozen

if TYPE_CHECKING:
    from transformers.models.sam2_video.modeling_sam2_video import Sam2VideoInferenceSession

IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1)
KEEP_FRAMES = 16
OBJ_ID = 1  # one object: the traversable ground


@dataclass(frozen=True)
class GroundedSam2Params:
    """Prompts and thresholds. ``box_threshold``: min. sigmoid score of a box (as in
    Grounded-SAM); ``detector_size``: shorter image side fed to GroundingDINO (pixels)."""

    prompts: tuple[str, ...] = ("ground", "road", "path", "trail", "gravel", "grass")
    box_threshold: float = 0.35
    detector_size: int = 800
    detector_max_size: int = 1333


def _normalise(rgb: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, h, w) float, antialiased resize, ImageNet mean/std."""
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float()[None] / 255.0
    x = F.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)[0]
    return (x - IMAGENET_MEAN) / IMAGENET_STD


class GroundedSam2Backend:
    """See the module docstring. Build with :meth:`from_pretrained`."""

    name = "grounded-sam2"

    def __init__(
        self,
        detector,
        tokenizer,
        sam,
        params: GroundedSam2Params | None = None,
        device: str = "cpu",
    ) -> None:
        self.detector = detector.eval().requires_grad_(False).to(device)
        self.tokenizer = tokenizer
        self.sam = sam.eval().requires_grad_(False).to(device)
        self.params = params or GroundedSam2Params()
        self.device = device
        self.size = int(self.sam.config.image_size)
        self.session: Sam2VideoInferenceSession | None = None
        self._iou: torch.Tensor | None = None
        self.sam.mask_decoder.register_forward_hook(self._capture_iou)
        text = " . ".join(self.params.prompts) + " ."
        enc = tokenizer([text], return_tensors="pt")
        self.text = {k: v.to(device) for k, v in enc.items()}

    @classmethod
    def from_pretrained(
        cls,
        detector: str,
        sam: str,
        params: GroundedSam2Params | None = None,
        device: str = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> GroundedSam2Backend:
        """Load both models (hub ids or local folders) with ``from_pretrained``."""
        from transformers import AutoTokenizer, GroundingDinoForObjectDetection, Sam2VideoModel

        det = load_frozen(
            GroundingDinoForObjectDetection, detector, dtype, "GroundingDINO detector", "--detector"
        )
        try:
            tok = AutoTokenizer.from_pretrained(detector)
        except (OSError, ValueError) as exc:
            raise CatvizError(
                f"cannot load the tokenizer of {detector!r}: {str(exc).splitlines()[0]}"
            ) from None
        sam_model = load_frozen(Sam2VideoModel, sam, dtype, "SAM 2 video model", "--sam")
        return cls(det, tok, sam_model, params, device)

    # ------------------------------------------------------------------ models
    def _capture_iou(self, module, inputs, output) -> None:
        self._iou = output[1].detach()

    @torch.no_grad()
    def detect(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (N, 4) x0, y0, x1, y1 in image pixels and scores (N,) above the threshold."""
        h, w = rgb.shape[:2]
        p = self.params
        scale = min(p.detector_size / min(h, w), p.detector_max_size / max(h, w))
        size = (max(1, round(h * scale)), max(1, round(w * scale)))
        dtype = next(self.detector.parameters()).dtype
        px = _normalise(rgb, size)[None].to(self.device, dtype)
        out = self.detector(
            pixel_values=px, pixel_mask=torch.ones_like(px[:, 0], dtype=torch.long), **self.text
        )
        valid = self.text["attention_mask"][0].bool()
        n_tok = min(int(valid.numel()), out.logits.shape[-1])
        scores = out.logits[0, :, :n_tok].float().sigmoid()
        scores = scores[:, valid[:n_tok]].max(dim=-1).values
        cx, cy, bw, bh = out.pred_boxes[0].float().unbind(-1)
        boxes = torch.stack(
            [(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h], -1
        )
        keep = scores >= p.box_threshold
        return boxes[keep].cpu().numpy(), scores[keep].cpu().numpy()

    def _new_session(self, height: int, width: int) -> Sam2VideoInferenceSession:
        from transformers.models.sam2_video.modeling_sam2_video import Sam2VideoInferenceSession

        s = Sam2VideoInferenceSession(
            inference_device=self.device,
            inference_state_device=self.device,
            video_storage_device=self.device,
            dtype=next(self.sam.parameters()).dtype,
        )
        s.video_height, s.video_width = height, width
        return s

    def _trim(self) -> None:
        s = self.session
        if s is None or not s.processed_frames:
            return
        last = max(s.processed_frames)
        for k in [k for k in s.processed_frames if k <= last - KEEP_FRAMES]:
            s.processed_frames.pop(k)
            for out in s.output_dict_per_obj.values():
                out["non_cond_frame_outputs"].pop(k, None)

    @torch.no_grad()
    def _run(self, rgb: np.ndarray) -> tuple[np.ndarray, float | None]:
        """Stream one frame into the session: (H, W) bool mask and predicted IoU."""
        h, w = rgb.shape[:2]
        dtype = next(self.sam.parameters()).dtype
        px = _normalise(rgb, (self.size, self.size)).to(self.device, dtype)
        self._iou = None
        out = self.sam(inference_session=self.session, frame=px)
        logits = F.interpolate(
            out.pred_masks[:1].float(), size=(h, w), mode="bilinear", align_corners=False
        )[0, 0]
        self._trim()
        iou = None if self._iou is None else float(self._iou.float().max().clamp(0, 1))
        return (logits > 0).cpu().numpy(), iou

    def _to_model(self, xy: np.ndarray, h: int, w: int) -> np.ndarray:
        return xy * np.array([self.size / w, self.size / h], np.float32)

    # ------------------------------------------------------------------ interface
    def propose(self, inp: LabelInput) -> Step:
        h, w = inp.rgb.shape[:2]
        boxes, scores = self.detect(inp.rgb)
        pts = inp.seeds.points.astype(np.float32).reshape(-1, 2)
        # Ground the text boxes in the trajectory: keep those holding a path point.
        if len(pts) and len(boxes):
            u, v = pts[None, :, 0], pts[None, :, 1]
            inside = (
                (u >= boxes[:, None, 0])
                & (u <= boxes[:, None, 2])
                & (v >= boxes[:, None, 1])
                & (v <= boxes[:, None, 3])
            ).any(1)
            boxes, scores = boxes[inside], scores[inside]
        coords, labels = [], []
        if len(boxes):
            box = np.array(
                [boxes[:, 0].min(), boxes[:, 1].min(), boxes[:, 2].max(), boxes[:, 3].max()],
                np.float32,
            ).clip(0, [w, h, w, h])
            coords.append(self._to_model(box.reshape(2, 2), h, w))
            labels += [2, 3]  # SAM's box corner labels (top-left, bottom-right)
        if len(pts):
            coords.append(self._to_model(pts, h, w))
            labels += [1] * len(pts)
        self.session = self._new_session(h, w)
        if not labels:
            # No box and no path point: nothing to prompt SAM 2 with.
            return Step(
                enforce_seeds(np.zeros((h, w), bool), inp.seeds), None, {"boxes": [], "points": 0}
            )
        obj = self.session.obj_id_to_idx(OBJ_ID)
        self.session.add_point_inputs(
            obj,
            0,
            {
                "point_coords": torch.from_numpy(np.concatenate(coords))[None, None].to(
                    self.device
                ),
                "point_labels": torch.tensor(labels, dtype=torch.int32)[None, None].to(self.device),
            },
        )
        self.session.obj_with_new_inputs = [OBJ_ID]
        mask, iou = self._run(inp.rgb)
        info = {
            "boxes": [[round(float(v), 1) for v in b] for b in boxes],
            "box_scores": [round(float(s), 3) for s in scores],
            "points": len(pts),
        }
        return Step(enforce_seeds(mask, inp.seeds), iou, info)

    def track(self, inp: LabelInput, prior: Propagation) -> Step:
        if self.session is None:
            return self.propose(inp)
        mask, iou = self._run(inp.rgb)
        return Step(enforce_seeds(mask, inp.seeds), iou)

    def restart_from(self, inp: LabelInput, mask: np.ndarray) -> None:
        """A new session conditioned on ``mask`` (a human's or a resumed frame's)."""
        h, w = inp.rgb.shape[:2]
        self.session = self._new_session(h, w)
        obj = self.session.obj_id_to_idx(OBJ_ID)
        m = torch.from_numpy(mask.astype(np.float32))[None, None]
        m = (
            F.interpolate(
                m, size=(self.size, self.size), mode="bilinear", antialias=True, align_corners=False
            )
            >= 0.5
        ).float()
        self.session.add_mask_inputs(obj, 0, m.to(self.device))
        self.session.obj_with_new_inputs = [OBJ_ID]
        self._run(inp.rgb)
