"""A chat vision-language model through transformers: images + a question -> answers.

Any model that ``AutoModelForImageTextToText`` loads with a processor whose chat template
takes ``{"type": "image"}`` parts (Qwen2-VL, Qwen2.5-VL, Qwen3-VL and others). Where the
model's ``AutoProcessor`` cannot be built here (transformers 5 builds Qwen's video
processor with torchvision, which catviz does not install), the image processor and the
tokenizer are loaded apart and the prompt's image placeholder is expanded to the image's
patch count the way Qwen's processor does (``image_grid_thw`` / ``merge_size^2`` tokens).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catviz.core.errors import CatvizError

MAX_NEW_TOKENS = 256
TEMPERATURE = 0.7


@dataclass
class VlmRunner:
    """A loaded VLM; ``source`` the hub id or folder, ``revision`` what was asked for,
    ``commit`` the hub commit the files came from (None for a plain folder)."""

    # Any: what transformers' Auto* classes load depends on the checkpoint
    model: Any
    processor: Any | None  # the model's AutoProcessor, when it could be built
    image_processor: Any | None
    tokenizer: Any
    source: str
    revision: str | None
    commit: str | None

    @classmethod
    def from_pretrained(cls, source: str, revision: str | None = None) -> VlmRunner:
        """Load ``source`` (a hub id or a local folder) for generation on the CPU."""
        import transformers as tf

        local = Path(source).is_dir()
        kwargs: dict[str, Any] = {"revision": revision, "local_files_only": local}
        try:  # safetensors only: a pickle in a folder a user hands in could run code
            model = tf.AutoModelForImageTextToText.from_pretrained(
                source, use_safetensors=True, **kwargs
            ).eval()
        except (OSError, ValueError, pickle.UnpicklingError) as exc:
            hint = (
                ""
                if local
                else "; no network here: pass a local folder or a hub id "
                "already in the Hugging Face cache"
            )
            raise CatvizError(
                f"--vlm {source}: could not load it as a chat "
                f"vision-language model ({str(exc).splitlines()[0]}){hint}"
            ) from None
        processor = image_processor = None
        try:
            processor = tf.AutoProcessor.from_pretrained(source, **kwargs)
            tokenizer = processor.tokenizer
        except (AttributeError, ImportError, OSError, TypeError, ValueError):
            image_processor = tf.AutoImageProcessor.from_pretrained(source, **kwargs)
            tokenizer = tf.AutoTokenizer.from_pretrained(source, **kwargs)
        commit = getattr(model.config, "_commit_hash", None)
        return cls(model, processor, image_processor, tokenizer, source, revision, commit)

    def _inputs(self, prompt: str, images: list[np.ndarray]) -> dict:
        from PIL import Image

        pil = [Image.fromarray(im) for im in images]
        messages = [
            {
                "role": "user",
                "content": [*({"type": "image"} for _ in pil), {"type": "text", "text": prompt}],
            }
        ]
        if self.processor is not None:
            text = self.processor.apply_chat_template(messages, add_generation_prompt=True)
            return dict(self.processor(text=[text], images=pil, return_tensors="pt"))
        text = self.tokenizer.apply_chat_template(
            messages, add_generation_prompt=True, tokenize=False
        )
        if self.image_processor is None:  # from_pretrained loads it when the processor fails
            raise CatvizError(
                f"--vlm {self.source}: neither its processor nor its image processor was loaded"
            )
        vision = self.image_processor(images=pil, return_tensors="pt")
        token = self._image_token()
        merge = getattr(self.image_processor, "merge_size", 1) ** 2
        parts = text.split(token)
        if len(parts) - 1 != len(pil):
            raise CatvizError(
                f"--vlm {self.source}: its chat template gave {len(parts) - 1} "
                f"image placeholders for {len(pil)} images"
            )
        expanded = parts[0]
        for grid, rest in zip(vision["image_grid_thw"], parts[1:], strict=True):
            expanded += token * (int(grid.prod()) // merge) + rest
        ids = self.tokenizer(expanded, return_tensors="pt")
        return {**dict(ids), **dict(vision)}

    def _image_token(self) -> str:
        token_id = getattr(self.model.config, "image_token_id", None)
        if token_id is None:
            raise CatvizError(
                f"--vlm {self.source}: its processor could not be built and "
                "its config names no image token"
            )
        return self.tokenizer.convert_ids_to_tokens(int(token_id))

    def answers(
        self,
        prompt: str,
        images: list[np.ndarray],
        samples: int,
        seed: int,
        max_new_tokens: int = MAX_NEW_TOKENS,
        temperature: float = TEMPERATURE,
    ) -> list[str]:
        """``samples`` sampled answers (seeds ``seed``, ``seed + 1``, ...)."""
        import torch

        inputs = self._inputs(prompt, images)
        n = inputs["input_ids"].shape[1]
        out = []
        for k in range(samples):
            torch.manual_seed(seed + k)
            with torch.inference_mode():
                ids = self.model.generate(
                    **inputs, max_new_tokens=max_new_tokens, do_sample=True, temperature=temperature
                )
            out.append(self.tokenizer.decode(ids[0, n:], skip_special_tokens=True))
        return out
