"""The fc6 model's forward with oneDNN's fused primitives: the same numbers, fewer passes.

The eager forward of ``vision_features``'s VGG16-fc6 runs every convolution, then its ReLU
as a separate pass over the activations (16 % of a bf16 forward at 64 px on one core), and
its bf16 fc6 product re-packs the 205 MB weight for AMX on every batch. Here each
convolution and its ReLU are one oneDNN primitive (``mkldnn._convolution_pointwise`` with a
ReLU post-op: the ReLU acts on the rounded output exactly as the separate pass did) and, in
bf16, the convolution and fc6 weights are packed once into the layout the kernels read
(``mkldnn._reorder_*_weight``), so the same kernels accumulate in the same order.

Bit for bit the same as the eager forward (``tests/test_vision_features.py`` compares them,
and 2536 object-view frames of four default samples were compared in bf16 at 64 px and fp32
at 32 and 64 px). In fp32 the fc6 product stays ATen's (BLAS, which oneDNN's product does not
equal). Measured on one core (bf16, 64 px, batches of 32): 6.0 -> 4.4 ms per frame.

``fused_forward(model, input_size, batch_size)`` gives the forward (built once per model and
shape, packed weights held with it), or None where oneDNN is not available; the model
itself is left unchanged.
"""
from __future__ import annotations

import weakref
from typing import Callable

_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _torch():
    import torch  # on demand: seconds to import, needed only where fc6 is computed

    return torch


def available() -> bool:
    """Whether this torch build has the oneDNN fused operators."""
    torch = _torch()
    ops = torch.ops.mkldnn
    return bool(torch.backends.mkldnn.is_available()) and all(
        hasattr(ops, name) for name in ("_convolution_pointwise", "_reorder_convolution_weight",
                                        "_linear_pointwise", "_reorder_linear_weight"))


def _layer_plan(model) -> list[tuple[str, object]] | None:
    """The feature stack as steps ('conv_relu', conv) / ('module', m); None for a model
    whose stack is not convolutions each followed by a ReLU, and pools."""
    nn = _torch().nn
    layers = list(model.features)
    steps: list[tuple[str, object]] = []
    i = 0
    while i < len(layers):
        m = layers[i]
        if isinstance(m, nn.Conv2d):
            if i + 1 >= len(layers) or not isinstance(layers[i + 1], nn.ReLU):
                return None
            steps.append(("conv_relu", m))
            i += 2
        elif isinstance(m, nn.MaxPool2d):
            steps.append(("module", m))
            i += 1
        else:
            return None
    return steps


def _build(model, input_size: int, batch_size: int) -> Callable | None:
    torch = _torch()
    nn = torch.nn
    steps = _layer_plan(model)
    head = list(model.classifier)
    if steps is None or len(head) != 2 or not isinstance(head[0], nn.Linear) or not isinstance(head[1], nn.ReLU):
        return None
    fc6 = head[0]
    packed = fc6.weight.dtype == torch.bfloat16
    ops = torch.ops.mkldnn
    convs = []
    size = int(input_size)
    with torch.inference_mode():
        for kind, m in steps:
            if kind == "module":
                convs.append((None, m))
                size = max(1, size // 2)  # VGG's 2x2 pools; the size only hints the packing
                continue
            w = m.weight
            if packed:
                w = ops._reorder_convolution_weight(m.weight, m.padding, m.stride, m.dilation, m.groups,
                                                    [int(batch_size), m.in_channels, size, size])
            convs.append((w, m))
        fc6_weight = ops._reorder_linear_weight(fc6.weight, int(batch_size)) if packed else None

    def forward(x):
        for w, m in convs:
            if w is None:
                x = m(x)
            else:
                x = ops._convolution_pointwise(x, w, m.bias, m.padding, m.stride, m.dilation, m.groups,
                                               "relu", [None], "")
        x = torch.flatten(model.avgpool(x), 1)
        if fc6_weight is None:
            return torch.relu_(fc6(x))
        return ops._linear_pointwise(x, fc6_weight, fc6.bias, "relu", [], "")

    return forward


def fused_forward(model, input_size: int, batch_size: int) -> Callable | None:
    """The fused forward of an fc6 model for inputs of ``input_size`` px in batches of
    ``batch_size`` (a shorter last batch included); None without oneDNN or for a model of
    another shape (use the model itself then)."""
    if not available():
        return None
    per_model = _CACHE.setdefault(model, {})
    key = (int(input_size), int(batch_size))
    if key not in per_model:
        per_model[key] = _build(model, input_size, batch_size)
    return per_model[key]
