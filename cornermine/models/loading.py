"""Loading networks: checkpoints with ``weights_only`` + strict keys, and users' own models.

Every loader returns a *runner*: a callable mapping a (N, 3, h, w) float32 tensor of
normalised RGB on the runner's device to (N, C, h', w') float32 logits (any h', w').
``static_shape`` is (N or None, H or None, W or None) for models exported with fixed sizes.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from cornermine.errors import ModelError, UsageError, first_line

log = logging.getLogger(__name__)

_WRAPPER_KEYS = ("state_dict", "model")
_PREFIXES = ("module.", "model.")


def load_checkpoint(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict from ``path`` with ``torch.load(weights_only=True)`` (never a full unpickle).

    Unwraps ``{"state_dict": ...}``/``{"model": ...}`` and strips ``module.`` prefixes.
    """
    try:
        sd = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several unrelated types for a bad file
        raise ModelError(f"{path}: not a loadable weights file ({type(e).__name__}: {first_line(e)})") from e
    for key in _WRAPPER_KEYS:
        if isinstance(sd, dict) and isinstance(sd.get(key), dict):
            sd = sd[key]
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise ModelError(f"{path}: expected a dict of tensors (a state dict)")
    for prefix in _PREFIXES:
        if sd and all(k.startswith(prefix) for k in sd):
            sd = {k[len(prefix):]: v for k, v in sd.items()}
    return sd


def load_strict(model: nn.Module, path: str | Path) -> nn.Module:
    """Load ``path`` into ``model`` with ``strict=True``; ModelError (one line) on any mismatch."""
    sd = load_checkpoint(path)
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as e:
        missing = sorted(set(model.state_dict()) - set(sd))
        extra = sorted(set(sd) - set(model.state_dict()))
        detail = f"missing {missing[:3]}, unexpected {extra[:3]}" if missing or extra else first_line(e)
        raise ModelError(f"{path} does not fit {type(model).__name__}: {detail}") from e
    return model.eval()


class TorchRunner:
    """Runs an ``nn.Module``/ScriptModule/exported module; optional float16 (CUDA only)
    or bfloat16 (``dtype``): the input is cast to it, the logits come back float32.
    ``all_outputs``: a module that returns a tuple gives all of it (each float32), not just
    its first entry (a pretrained model's (logits, features))."""

    def __init__(self, module: Callable, device: torch.device, half: bool = False,
                 static_shape: tuple[int | None, int | None, int | None] = (None, None, None),
                 channels_last: bool = False, dtype: torch.dtype | None = None,
                 all_outputs: bool = False) -> None:
        self.module = module
        self.device = device
        self.half = half
        self.dtype = torch.float16 if half else dtype
        self.static_shape = static_shape
        self.channels_last = channels_last
        self.all_outputs = all_outputs

    def __call__(self, x: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        if self.dtype is not None:
            x = x.to(self.dtype)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        y = self.module(x)
        if self.all_outputs and isinstance(y, (tuple, list)):
            return tuple(t.float() for t in y)
        if isinstance(y, (tuple, list)):
            y = y[0]
        elif isinstance(y, dict):
            y = y.get("out", next(iter(y.values())))
        return y.float()


def fuse_conv_bn(model: nn.Module) -> nn.Module:
    """Fold every eval-mode BatchNorm that directly follows a conv into that conv, in place.

    Finds conv/BN pairs as attributes ``conv``/``bn`` of one module or as consecutive
    ``nn.Sequential`` entries; the BN becomes ``nn.Identity``. Outputs change by float
    rounding only (about 1e-5 on ESPNetv2 logits); use it after strict loading.
    """
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    for module in model.modules():
        conv, bn = getattr(module, "conv", None), getattr(module, "bn", None)
        if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
            module.conv, module.bn = fuse_conv_bn_eval(conv, bn), nn.Identity()
        if isinstance(module, nn.Sequential):
            for i in range(len(module) - 1):
                if isinstance(module[i], nn.Conv2d) and isinstance(module[i + 1], nn.BatchNorm2d):
                    module[i], module[i + 1] = fuse_conv_bn_eval(module[i], module[i + 1]), nn.Identity()
    return model


def module_runner(model: nn.Module, device: torch.device, half: bool,
                  channels_last: bool = False, dtype: torch.dtype | None = None,
                  all_outputs: bool = False) -> TorchRunner:
    """A runner for an eager model, moved to ``device`` (float16 when ``half``, else
    ``dtype`` such as bfloat16 if given; NHWC memory layout when ``channels_last``, which
    is faster for ESPNetv2's depthwise convs; ``all_outputs`` as :class:`TorchRunner`)."""
    model = model.eval().to(device)
    dtype = torch.float16 if half else dtype
    if dtype is not None:
        model = model.to(dtype)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    return TorchRunner(model, device, half, channels_last=channels_last, dtype=dtype,
                       all_outputs=all_outputs)


def load_torchscript(path: str | Path, device: torch.device) -> TorchRunner:
    """A TorchScript archive (``torch.jit.save``) as a float32 runner."""
    try:
        with warnings.catch_warnings():  # torch >= 2.10 deprecates TorchScript; it still loads
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(path), map_location=device)
    except Exception as e:
        raise ModelError(f"{path}: cannot load as TorchScript ({first_line(e)})") from e
    module.eval()
    return TorchRunner(module, device)


def load_exported(path: str | Path, device: torch.device) -> TorchRunner:
    """A ``torch.export`` program (``.pt2``) as a float32 runner; fixed input dims are reported."""
    try:
        program = torch.export.load(str(path))
    except Exception as e:
        raise ModelError(f"{path}: cannot load as a torch.export .pt2 ({first_line(e)})") from e
    shape: tuple[int | None, ...] = (None, None, None)
    inputs = [n for n in program.graph.nodes if n.op == "placeholder"
              and n.name in program.graph_signature.user_inputs]
    if inputs and "val" in inputs[0].meta:
        dims = tuple(inputs[0].meta["val"].shape)
        shape = tuple(d if isinstance(d, int) else None for d in (dims[0], dims[2], dims[3]))
    module = program.module().to(device)
    return TorchRunner(module, device, static_shape=shape)  # type: ignore[arg-type]


class OnnxRunner:
    """An ONNX model through onnxruntime (the optional extra ``cornermine[onnx]``)."""

    def __init__(self, path: str | Path, device: torch.device) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise ModelError("--segmenter onnx:PATH needs onnxruntime: pip install 'cornermine[onnx]'") from e
        providers = ["CPUExecutionProvider"]
        if device.type == "cuda" and "CUDAExecutionProvider" in ort.get_available_providers():
            providers.insert(0, "CUDAExecutionProvider")
        try:
            self.session = ort.InferenceSession(str(path), providers=providers)
        except Exception as e:
            raise ModelError(f"{path}: cannot load as ONNX ({first_line(e)})") from e
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        dims = list(inp.shape) + [None] * 4
        self.static_shape = tuple(d if isinstance(d, int) else None for d in (dims[0], dims[2], dims[3]))
        self.device = device

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        feed = {self.input_name: x.detach().cpu().numpy().astype(np.float32, copy=False)}
        y = self.session.run(None, feed)[0]
        return torch.from_numpy(np.ascontiguousarray(y)).float().to(self.device)


def pick_device(device: str) -> torch.device:
    """``auto`` -> CUDA when available, else CPU; ``cuda`` without CUDA is a UsageError."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError(f"--device {device}: CUDA is not available (torch {torch.__version__})")
    return torch.device(device)
