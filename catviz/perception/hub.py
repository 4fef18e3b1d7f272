"""Loading frozen transformers models by hub id or local folder, with one clear error."""

from __future__ import annotations

import pickle
from typing import TYPE_CHECKING, TypeVar

import torch

from catviz.core.errors import CatvizError

if TYPE_CHECKING:  # transformers is imported lazily: it takes seconds
    from transformers import PreTrainedModel


M = TypeVar("M", bound="PreTrainedModel")


def load_frozen(
    model_cls: type[M], source: str | None, dtype: torch.dtype, what: str, flag: str
) -> M:
    """``model_cls.from_pretrained(source)`` in eval mode with gradients off.

    ``what`` names the model in errors ("DINOv3 encoder"), ``flag`` the option that sets
    ``source`` ("--encoder"). Nothing can be downloaded on an offline machine, so a hub id
    that is not cached fails: the error says to pass a local folder instead.
    """
    if not source:
        raise CatvizError(f"{what} needs a hub id or a local folder ({flag})")
    try:
        # safetensors only: a pickle (pytorch_model.bin) in a folder a user hands in could
        # run code; torch's weights_only refusal of one was a traceback (UnpicklingError)
        model = model_cls.from_pretrained(source, dtype=dtype, use_safetensors=True)
    except (OSError, ValueError, pickle.UnpicklingError) as exc:
        raise CatvizError(
            f"cannot load {what} {source!r}: {str(exc).splitlines()[0]} "
            "(catviz loads safetensors weights only; no network here? pass a local folder "
            "saved with save_pretrained)"
        ) from None
    return model.eval().requires_grad_(False)
