"""The fused CTRNN recurrence: many networks, one time loop, hand-written BPTT.

All networks of a forward pass (every modality's encoder of every ensemble member) run as
one batched recurrence over K = members x networks:

    z_{t+1} = a * z_t + cb + [cx * x_t, 0] + tanh(z_t) @ V        for t = 0 .. T-1

with ``x`` [T, K, B, I] the input placed on the first I (IO) units, ``cx`` [K, I] the input
gain 1/tau of those units, ``cb`` [K, H] the scaled bias b/tau, ``a`` [K, H] the leak
1 - 1/tau, ``V`` [K, H, H] the scaled recurrent weights (diag(1/tau) W)^T and ``z0``
[K, B, H]. Per step the forward is one batched matrix product and three element-wise ops
written into preallocated buffers. The backward (:class:`_Recurrence`) runs
back-propagation through time in the same kind of tight loop with a rolling gradient
buffer, accumulating the weight, leak, gain and bias gradients step by step while the
step's data is in cache; no tensor of the size [T, K, B, H] is created besides the saved
states. Nothing inside the loop recomputes timescales: ``a``, ``cx``, ``cb`` and ``V`` are
computed once per forward.

``impl="native"`` (the models' default) runs the same loops compiled
(``model/native/recurrence.cpp``, built on first use; see ``model.native``). In float32 on a
CPU with AVX-512, or AVX2 and FMA (``NATIVE_TILED``), its products are register-tiled kernels
of its own over the rows whose sequence is still running (the states kept in slots ordered by each row's
last step, so that the gathered output maps rows to slots), with the element-wise step in
their epilogue; otherwise per step one ATen batched product and one pass over the states in
each direction, and the weight gradient as one product per 16 steps. Where it cannot be built, it falls back to ``impl="fused"``, the
Python loop below, with a warning. ``impl="reference"`` selects the plain per-step autograd
loop with the same signature (the ground truth the tests compare against).
"""
from __future__ import annotations

import torch

from model import native

IMPLEMENTATIONS: tuple[str, ...] = ("native", "fused", "reference")
# "bf16": the compiled loops take each step's products y @ V and g @ V^T and the weight
# gradient's products with bfloat16 operands; states, gradients and their sums stay float32.
# With AMX-BF16 (and NATIVE_TILED) they are tile products over the rows still running, summed
# in float32 by the tiles; elsewhere ATen's bfloat16 bmm over all rows (its sums rounded to
# bfloat16 too), per step and per 16-step weight-gradient chunk
PRECISIONS: tuple[str, ...] = ("fp32", "bf16")
# what a command line may ask for: "auto" is bf16 where those products run on AMX tiles
PRECISION_CHOICES: tuple[str, ...] = ("auto",) + PRECISIONS
NATIVE_CHUNK = 16  # steps per weight-gradient product in the compiled backward (1: every step)
# float32 in the compiled loops: register-tiled AVX-512 or AVX2 products over the rows still
# running, the step's element-wise work in their epilogue (False: ATen's batched products)
NATIVE_TILED = True
_CHUNK = 64  # steps of 1 - y^2 computed at a time in the backward (stays in cache)


class _Workspace:
    """Reusable state buffers, so that a training loop does not pay the kernel's first-touch
    page faults on hundreds of megabytes every batch (measured: about 3x the cost of
    rewriting the same memory). A buffer is lent by :meth:`take` with at least the steps
    asked for and handed back by :meth:`give`; at most ``limit_bytes`` are kept."""

    def __init__(self, limit_bytes: int = 1 << 30):
        self.limit = limit_bytes
        self.free: list[torch.Tensor] = []

    def take(self, steps: int, like: torch.Tensor) -> torch.Tensor:
        k, b, h = like.shape
        for i, buf in enumerate(self.free):
            if (buf.shape[1:] == like.shape and buf.shape[0] >= steps and buf.dtype == like.dtype
                    and buf.device == like.device):
                return self.free.pop(i)[:steps]
        return like.new_empty(-(-steps // _CHUNK) * _CHUNK, k, b, h)[:steps]

    def give(self, *buffers: torch.Tensor) -> None:
        for buf in buffers:
            base = buf._base if buf._base is not None else buf
            self.free.insert(0, base)
        total = 0
        for i, buf in enumerate(self.free):
            total += buf.numel() * buf.element_size()
            if total > self.limit:
                del self.free[i:]
                break


_WORKSPACE = _Workspace()


def _gather_last(Z: torch.Tensor, last: torch.Tensor, slot: torch.Tensor | None = None) -> torch.Tensor:
    """Z[last[k, b], k, b]; with ``slot`` [K, B], row b of network k is held at Z[:, k, slot[k, b]]."""
    k, b = last.shape
    rows = torch.arange(b, device=Z.device)[None, :] if slot is None else slot
    return Z[last, torch.arange(k, device=Z.device)[:, None], rows]


def _state_buffers(steps: int, z0: torch.Tensor, pooled: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Z [steps, K, B, H] and Y [steps + 1, K, B, H]; lent by the workspace when ``pooled``
    (only gathered states leave the Function, so the buffers can be reused)."""
    if pooled:
        return _WORKSPACE.take(steps, z0), _WORKSPACE.take(steps + 1, z0)
    return z0.new_empty(steps, *z0.shape), z0.new_empty(steps + 1, *z0.shape)


def _finish_forward(ctx, x, Z, Y, a, V, z0, last, grad_needed, slot=None) -> torch.Tensor:
    """Save what the backward needs (or hand pooled buffers back) and return the output."""
    if last is None:
        ctx.save_for_backward(x, Z, Y, a, V, z0, last)
        return Z
    out = _gather_last(Z, last, slot)
    if grad_needed:
        ctx.save_for_backward(x, Z, Y, a, V, z0, last)
        ctx.released = False
    else:
        _WORKSPACE.give(Z, Y)
    return out


def _saved(ctx) -> tuple:
    if getattr(ctx, "released", False):
        raise RuntimeError("the fused recurrence supports one backward per forward "
                           "(retain_graph is not supported; use impl='reference')")
    return ctx.saved_tensors


class _Recurrence(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, cx, cb, a, V, z0, last, grad_needed):
        steps, n_in = x.shape[0], x.shape[-1]
        Z, Y = _state_buffers(steps, z0, last is not None)
        torch.tanh(z0, out=Y[0])
        a3, cb3 = a.unsqueeze(1), cb.unsqueeze(1)
        zs, ys = Z.unbind(0), Y.unbind(0)
        cx3, xs = cx.unsqueeze(1), x.unbind(0)
        previous = z0
        for t in range(steps):
            zt = zs[t]
            torch.addcmul(cb3, a3, previous, out=zt)
            zt.baddbmm_(ys[t], V)
            if n_in:
                zt[..., :n_in].addcmul_(cx3, xs[t])
            torch.tanh(zt, out=ys[t + 1])
            previous = zt
        return _finish_forward(ctx, x, Z, Y, a, V, z0, last, grad_needed)

    @staticmethod
    def backward(ctx, grad_out):
        x, Z, Y, a, V, z0, last = _saved(ctx)
        steps, k, b, h = Z.shape
        n_in = x.shape[-1]
        Vt = V.transpose(1, 2).contiguous()
        a3 = a.unsqueeze(1)
        ys, zs = Y.unbind(0), Z.unbind(0)
        inject: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        if last is not None:  # where each sequence's output gradient enters
            order = torch.argsort(last.reshape(-1))
            flat = last.reshape(-1)[order]
            steps_hit, counts = torch.unique_consecutive(flat, return_counts=True)
            for t, chunk in zip(steps_hit.tolist(), torch.split(order, counts.tolist())):
                inject[t] = (chunk // b, chunk % b)
        g = z0.new_zeros(k, b, h)
        nxt = z0.new_empty(k, b, h)
        if last is None:
            g.copy_(grad_out[steps - 1])
        elif steps - 1 in inject:
            kk, bb = inject[steps - 1]
            g[kk, bb] = grad_out[kk, bb]
        grad_V = z0.new_zeros(k, h, h)
        leak = z0.new_zeros(k, b, h)  # sum_t g_t * z_{t-1}
        total = z0.new_zeros(k, b, h)  # sum_t g_t
        gain = z0.new_zeros(k, b, n_in)  # sum_t g_t[IO] * x_t
        xs = x.unbind(0)
        D = z0.new_empty(min(_CHUNK, steps), k, b, h)
        one = z0.new_ones(())  # a fresh 19 MB ones tensor per chunk cost ~20 ms of page faults
        for t in range(steps - 1, -1, -1):
            grad_V.baddbmm_(ys[t].transpose(1, 2), g)
            leak.addcmul_(g, zs[t - 1] if t else z0)
            total.add_(g)
            if n_in:
                gain.addcmul_(g[..., :n_in], xs[t])
            if t == 0:
                break
            row = (t - 1) % _CHUNK
            if row == _CHUNK - 1 or t == steps - 1:  # refill 1 - y^2 for steps t-1-row .. t-1
                lo = t - 1 - row
                block = Y[lo + 1:t + 1]
                torch.addcmul(one, block, block, value=-1.0, out=D[:t - lo])  # no [64, K, B, H] temp
            torch.bmm(g, Vt, out=nxt)
            nxt.mul_(D[row])
            nxt.addcmul_(g, a3)
            if last is None:
                nxt.add_(grad_out[t - 1])
            elif t - 1 in inject:
                kk, bb = inject[t - 1]
                nxt[kk, bb] += grad_out[kk, bb]
            g, nxt = nxt, g
        grad_cx = gain.sum(1) if ctx.needs_input_grad[1] else None
        grad_cb = total.sum(1) if ctx.needs_input_grad[2] else None
        grad_a = leak.sum(1) if ctx.needs_input_grad[3] else None
        grad_z0 = None
        if ctx.needs_input_grad[5]:
            d0 = 1.0 - Y[0] * Y[0]
            grad_z0 = a3 * g + d0 * torch.bmm(g, Vt)
        if last is not None:  # the buffers came from the workspace: lend them out again
            ctx.released = True
            _WORKSPACE.give(Z, Y)
        return None, grad_cx, grad_cb, grad_a, grad_V, grad_z0, None, None


class _NativeRecurrence(torch.autograd.Function):
    """The same recurrence and BPTT as :class:`_Recurrence`, each a C++ time loop
    (``model/native/recurrence.cpp``)."""

    @staticmethod
    def forward(ctx, x, cx, cb, a, V, z0, last, grad_needed, bf16):
        ctx.bf16 = bf16
        Z, Y = _state_buffers(x.shape[0], z0, last is not None)
        ctx.tiled = NATIVE_TILED
        no_last = z0.new_empty(0, dtype=torch.long)
        slot = native.load().forward(x, cx, cb, a, V, z0, no_last if last is None else last, Z, Y,
                                     bf16, ctx.tiled)
        return _finish_forward(ctx, x, Z, Y, a, V, z0, last, grad_needed, slot)

    @staticmethod
    def backward(ctx, grad_out):
        x, Z, Y, a, V, z0, last = _saved(ctx)
        no_last = z0.new_empty(0, dtype=torch.long)
        grad_cx, grad_cb, grad_a, grad_V, grad_z0 = native.load().backward(
            grad_out, x, Z, Y, a, V, z0, no_last if last is None else last, NATIVE_CHUNK, ctx.bf16,
            ctx.tiled)
        if last is not None:
            ctx.released = True
            _WORKSPACE.give(Z, Y)
        needs = ctx.needs_input_grad
        return (None, grad_cx if needs[1] else None, grad_cb if needs[2] else None,
                grad_a if needs[3] else None, grad_V if needs[4] else None,
                grad_z0 if needs[5] else None, None, None, None)


def native_available() -> bool:
    """Whether the compiled recurrence could be built here (see ``model.native``)."""
    return native.load() is not None


def resolve_precision(precision: str, impl: str = "native") -> str:
    """The precision a run trains with: ``"auto"`` is ``"bf16"`` where ``impl`` is the compiled
    recurrence and it takes its bf16 products on AMX tiles (the tiled path), else ``"fp32"``;
    ``"fp32"`` and ``"bf16"`` are returned as they are."""
    if precision not in PRECISION_CHOICES:
        raise ValueError(f"unknown precision {precision!r}; allowed: {', '.join(PRECISION_CHOICES)}")
    if precision != "auto":
        return precision
    amx = impl == "native" and NATIVE_TILED and native_available() and native.load().has_amx()
    return "bf16" if amx else "fp32"


def _reference(x, cx, cb, a, V, z0, last, steps):
    a3, cb3 = a.unsqueeze(1), cb.unsqueeze(1)
    z, states = z0, []
    for t in range(steps):
        drive = cb3.expand_as(z0)
        if x is not None:
            n_in = x.shape[-1]
            drive = torch.cat([drive[..., :n_in] + cx.unsqueeze(1) * x[t], drive[..., n_in:]], -1)
        z = a3 * z + drive + torch.bmm(torch.tanh(z), V)
        states.append(z)
    Z = torch.stack(states)
    return Z if last is None else _gather_last(Z, last)


def recurrence(x: torch.Tensor | None, cx: torch.Tensor | None, cb: torch.Tensor, a: torch.Tensor,
               V: torch.Tensor, z0: torch.Tensor, last: torch.Tensor | None = None,
               steps: int | None = None, impl: str = "fused", precision: str = "fp32") -> torch.Tensor:
    """Run K networks over T steps (T = ``x.shape[0]``, or ``steps`` when ``x`` is None).

    Returns every state [T, K, B, H] or, with ``last`` [K, B] (indices into T), the state at
    each sequence's own last step, [K, B, H]. ``precision="bf16"`` (impl native only; see
    ``PRECISIONS``) takes the products in bfloat16.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; allowed: {', '.join(PRECISIONS)}")
    if x is None:
        if steps is None:
            raise ValueError("a recurrence without input needs steps")
        x_steps = steps
    else:
        x_steps = x.shape[0]
        if cx is None:
            raise ValueError("an input needs its gain cx")
    if last is not None:
        last = last.to(device=z0.device, dtype=torch.long)
    if impl == "native" and not native_available():
        impl = "fused"  # model.native warned once why
    if impl in ("native", "fused"):
        if x is None:
            # a zero-width input carries the number of steps through the Function
            x = z0.new_zeros(x_steps, z0.shape[0], z0.shape[1], 0)
            cx = z0.new_zeros(z0.shape[0], 0)
        grad_needed = torch.is_grad_enabled() and any(
            t is not None and t.requires_grad for t in (cx, cb, a, V, z0))
        if impl == "native":
            return _NativeRecurrence.apply(x, cx, cb, a, V, z0, last, grad_needed,
                                           precision == "bf16" and z0.dtype == torch.float32)
        return _Recurrence.apply(x, cx, cb, a, V, z0, last, grad_needed)
    if impl == "reference":
        return _reference(x, cx, cb, a, V, z0, last, x_steps)
    raise ValueError(f"unknown recurrence implementation {impl!r}; allowed: {', '.join(IMPLEMENTATIONS)}")
