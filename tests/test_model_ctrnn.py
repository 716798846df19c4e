"""CTRNN layers: the update, the timescales, the adjacent wiring and the fused recurrence."""
from __future__ import annotations

import pytest
import torch

import model.fused as fused
from model.ctrnn import CTRNNStack, adjacent_mask, timescales
from model.fused import recurrence
from model.native import _cpu_flags as native_cpu_flags

SIZES = (3, 5, 4)


pytestmark = pytest.mark.usefixtures("one_thread")


def stack(variant: str, members: int = 1) -> CTRNNStack:
    return CTRNNStack(SIZES, (2.0, 5.0, 50.0), variant,
                      [torch.Generator().manual_seed(s) for s in range(members)])


def run_stack(net: CTRNNStack, x: torch.Tensor, z0: torch.Tensor, impl: str = "fused") -> torch.Tensor:
    """x [B, T, IO] through member 0 -> z [B, T, H]."""
    a, c, V = net.coefficients()
    Z = recurrence(x.permute(1, 0, 2)[:, None], c[:, :SIZES[0]], c * net.b, a, V, z0[None],
                   impl=impl)
    return Z[:, 0].permute(1, 0, 2)


def test_all_tau_one_is_an_elman_step():
    net = stack("ctrnn")
    with torch.no_grad():
        net.b.normal_()
    assert torch.equal(net.taus(), torch.ones(1, sum(SIZES)))
    x = torch.randn(2, 6, SIZES[0])
    z0 = torch.randn(2, sum(SIZES))
    W, b = net.masked_weights()[0], net.b[0]
    expected, z = [], z0
    for t in range(6):  # Elman: z_t = x_t + W tanh(z_{t-1}) + b, no leak
        z = torch.cat([x[:, t], torch.zeros(2, 9)], 1) + torch.tanh(z) @ W.T + b
        expected.append(z)
    got = run_stack(net, x, z0)
    assert torch.allclose(got, torch.stack(expected, 1), atol=1e-6)


def elman_reference(x: torch.Tensor, W: torch.Tensor, b: torch.Tensor, tau: torch.Tensor,
                    z0: torch.Tensor) -> torch.Tensor:
    """The update written out literally, one step at a time (the paper's equation).

    ``x`` [B, T, H] (input already placed on the IO units), ``W`` [H, H], ``b`` and ``tau``
    [H], ``z0`` [B, H]; returns the internal states ``z`` [B, T, H].
    """
    z, states = z0, []
    for t in range(x.shape[1]):
        y = torch.tanh(z)
        z = (1.0 - 1.0 / tau) * z + (1.0 / tau) * (x[:, t] + y @ W.T + b)
        states.append(z)
    return torch.stack(states, dim=1)


def test_literal_update_matches_the_fused_recurrence():
    net = stack("amtrnn")
    with torch.no_grad():
        net.U.normal_(0, 0.5)
        net.b.normal_()
    x = torch.randn(3, 9, SIZES[0])
    z0 = torch.randn(3, sum(SIZES))
    padded = torch.cat([x, torch.zeros(3, 9, 9)], 2)
    literal = elman_reference(padded, net.masked_weights()[0], net.b[0], net.taus()[0], z0)
    assert torch.allclose(run_stack(net, x, z0), literal, atol=1e-5)


def test_zero_U_gives_tau0_and_variants_differ():
    tau0 = torch.tensor([2.0] * 3 + [5.0] * 5 + [50.0] * 4)
    assert torch.allclose(stack("amtrnn").taus()[0], tau0)
    assert torch.equal(stack("mtrnn").taus()[0], tau0)
    assert torch.equal(stack("ctrnn").taus()[0], torch.ones(12))
    U = torch.full((12,), 0.3)
    assert torch.allclose(timescales("amtrnn", tau0, U), 1 + (tau0 - 1) * torch.exp(U))
    assert stack("mtrnn").U is None and stack("ctrnn").U is None


def test_gradients_reach_the_timescale_weights():
    net = stack("amtrnn")
    x = torch.randn(2, 8, SIZES[0])
    run_stack(net, x, torch.zeros(2, 12))[:, -1].pow(2).sum().backward()
    assert net.U.grad is not None
    for lo, hi in ((0, 3), (3, 8), (8, 12)):  # every layer's timescales get a signal
        assert net.U.grad[0, lo:hi].abs().sum() > 0


def test_adjacent_wiring_is_structural():
    mask = adjacent_mask(SIZES)
    assert not mask[:3, 8:].any() and not mask[8:, :3].any()
    assert mask[:3, :8].all() and mask[3:8].all() and mask[8:, 3:].all()
    net = stack("mtrnn")
    x = torch.randn(2, 10, SIZES[0])
    before = run_stack(net, x, torch.zeros(2, 12))
    with torch.no_grad():  # even explicit weights between IO and Cs have no effect
        net.W[0, :3, 8:] = 5.0
        net.W[0, 8:, :3] = -5.0
    assert torch.equal(run_stack(net, x, torch.zeros(2, 12)), before)
    run_stack(net, x, torch.zeros(2, 12)).sum().backward()
    assert net.W.grad[0, :3, 8:].abs().sum() == 0 and net.W.grad[0, 8:, :3].abs().sum() == 0
    # Cs cannot reach IO within one step: the first IO state ignores the initial Cs state
    z0 = torch.zeros(2, 12)
    z0[:, 8:] = 3.0
    assert torch.equal(run_stack(net, x, z0)[:, 0, :3], run_stack(net, x, torch.zeros(2, 12))[:, 0, :3])


def test_recurrent_init_is_orthogonal_per_layer():
    W = stack("ctrnn").W[0]
    io_block = W[:3, :8]  # IO hears IO and Cf: rows orthonormal
    assert torch.allclose(io_block @ io_block.T, torch.eye(3), atol=1e-5)
    cs_block = W[8:, 3:]
    assert torch.allclose(cs_block @ cs_block.T, torch.eye(4), atol=1e-5)


def test_the_compiled_recurrence_builds_here():
    # the default implementation; a machine without it trains on the slower Python loop
    assert fused.native_available(), fused.native.build_error()


def test_the_tiled_kernels_are_built_for_this_cpu():
    # the float32 tiled tier follows the CPU: AVX-512F, else AVX2 with FMA, else none (ATen);
    # so the tests with tiled=True below run the tier this CPU has
    flags = set(native_cpu_flags().split())
    want = "avx512" if "avx512f" in flags else "avx2" if {"avx2", "fma"} <= flags else ""
    module = fused.native.load()
    assert module.tiled_isa() == want and module.has_tiled() == bool(want)


@pytest.mark.parametrize("impl", ["fused", "native"])
@pytest.mark.parametrize("steps", [1, 17, 150])  # 150 crosses the backward's chunks (64; native 16)
@pytest.mark.parametrize("with_last", [False, True])
@pytest.mark.parametrize("with_input", [False, True])
def test_fused_matches_reference_values_and_gradients(impl, steps, with_last, with_input):
    g = torch.Generator().manual_seed(steps)
    K, B, H, I = 3, 4, 6, 2
    dt = torch.float64
    x = torch.randn(steps, K, B, I, dtype=dt, generator=g) if with_input else None
    cx = torch.rand(K, I, dtype=dt, generator=g).requires_grad_() if with_input else None
    cb = torch.randn(K, H, dtype=dt, generator=g).requires_grad_()
    a = torch.rand(K, H, dtype=dt, generator=g).requires_grad_()
    V = (0.5 * torch.randn(K, H, H, dtype=dt, generator=g)).requires_grad_()
    z0 = torch.randn(K, B, H, dtype=dt, generator=g).requires_grad_()
    last = torch.randint(0, steps, (K, B), generator=g) if with_last else None
    inputs = [t for t in (cx, cb, a, V, z0) if t is not None]
    results = []
    for kind in (impl, "reference"):
        out = recurrence(x, cx, cb, a, V, z0, last, steps=steps, impl=kind)
        weight = torch.randn(out.shape, dtype=dt, generator=torch.Generator().manual_seed(1))
        results.append([out, *torch.autograd.grad((out * weight).sum(), inputs)])
    for got, want in zip(*results):
        assert torch.allclose(got, want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("impl", ["fused", "native"])
def test_fused_refuses_a_second_backward(impl):
    cb = torch.zeros(1, 4, requires_grad=True)
    out = recurrence(torch.zeros(5, 1, 2, 2), torch.ones(1, 2), cb, torch.full((1, 4), 0.5),
                     torch.eye(4)[None], torch.zeros(1, 2, 4), torch.tensor([[4, 2]]), impl=impl)
    out.sum().backward(retain_graph=True)
    with pytest.raises(RuntimeError, match="one backward per forward"):
        out.sum().backward()


@pytest.mark.parametrize("impl", ["fused", "native"])
def test_workspace_reuses_buffers_without_leaking_state(impl):
    args = (torch.randn(30, 2, 3, 2), torch.ones(2, 2), torch.zeros(2, 5), torch.full((2, 5), 0.3),
            0.3 * torch.randn(2, 5, 5), torch.zeros(2, 3, 5), torch.full((2, 3), 29))
    first = recurrence(*args, impl=impl)
    fused._WORKSPACE.give(fused._WORKSPACE.take(31, torch.zeros(2, 3, 5)).fill_(7.0))
    assert torch.equal(recurrence(*args, impl=impl), first)


def test_without_a_compiler_native_falls_back_to_the_python_loop(monkeypatch):
    monkeypatch.setattr(fused.native, "_state", {"module": None, "error": "no compiler"})
    args = (torch.randn(9, 2, 3, 2), torch.ones(2, 2), torch.zeros(2, 5), torch.full((2, 5), 0.3),
            0.3 * torch.randn(2, 5, 5), torch.zeros(2, 3, 5))
    assert not fused.native_available() and fused.native.build_error() == "no compiler"
    assert torch.equal(recurrence(*args, impl="native"), recurrence(*args, impl="fused"))


@pytest.mark.parametrize("tiled", [True, False])
@pytest.mark.parametrize("shape", [(40, 3, 7, 82, 19, True), (30, 2, 30, 147, 0, False),
                                   (33, 4, 13, 20, 3, True), (9, 2, 3, 5, 2, False), (25, 5, 30, 82, 16, True),
                                   (20, 2, 30, 76, 13, True), (12, 2, 5, 16, 8, True)])
def test_float32_compiled_recurrence_matches_float64(tiled, shape, monkeypatch):
    # the compiled loops in float32 (tiled: the AVX-512 or AVX2 kernels over the rows still running, the
    # states held in slots ordered by each row's last step), against the float64 reference;
    # rows ending at different steps check that the rows skipped had no gradient to carry
    monkeypatch.setattr(fused, "NATIVE_TILED", tiled)
    T, K, B, H, I, with_last = shape
    g = torch.Generator().manual_seed(H)
    x = torch.randn(T, K, B, I, dtype=torch.float64, generator=g) if I else None
    params = [torch.rand(K, I, dtype=torch.float64, generator=g) if I else None,
              0.1 * torch.randn(K, H, dtype=torch.float64, generator=g),
              0.5 + 0.4 * torch.rand(K, H, dtype=torch.float64, generator=g),
              torch.randn(K, H, H, dtype=torch.float64, generator=g) / H ** 0.5,
              torch.randn(K, B, H, dtype=torch.float64, generator=g)]
    last = torch.randint(0, T, (K, B), generator=g) if with_last else None
    results = []
    for impl, dtype in (("native", torch.float32), ("reference", torch.float64)):
        inputs = [p.to(dtype).requires_grad_() if p is not None else None for p in params]
        out = recurrence(None if x is None else x.to(dtype), *inputs, last, steps=T, impl=impl)
        weight = torch.randn(out.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
        grads = torch.autograd.grad((out * weight.to(dtype)).sum(), [p for p in inputs if p is not None])
        results.append([out.detach().double(), *(q.double() for q in grads)])
    errors = [float((got - want).norm() / want.norm()) for got, want in zip(*results)]
    assert errors[0] < 1e-5 and max(errors[1:]) < 1e-3, errors


def test_compiled_tanh_is_within_a_few_ulp():
    # y_1 = tanh(z_0) @ I with no leak and no bias: the states' tanh itself
    x = torch.cat([torch.linspace(-12, 12, 2000), torch.logspace(-8, 0.5, 2000)])
    H = x.numel()
    z = recurrence(None, None, torch.zeros(1, H), torch.zeros(1, H), torch.eye(H)[None], x[None, None],
                   torch.zeros(1, 1, dtype=torch.long), steps=1, impl="native")[0, 0]
    want = torch.tanh(x.double())
    assert float(((z.double() - want).abs() / want.abs()).max()) < 5e-7


def _bf16_reference(x, cx, cb, a, V, z0, last, float_sums):
    """The recurrence with each step's product y @ V taken in bfloat16, by autograd: y and V
    rounded to bfloat16, their products summed in float32 (float_sums: the tile products) or
    the sums rounded to bfloat16 too (ATen's bfloat16 bmm)."""
    I, (K, B, H) = x.shape[-1], z0.shape
    z, states = z0, []
    for t in range(x.shape[0]):
        drive = torch.cat([cb[:, None, :I] + cx[:, None] * x[t], cb[:, None, I:].expand(K, B, H - I)], -1)
        if float_sums:
            prod = torch.bmm(torch.tanh(z).bfloat16().float(), V.bfloat16().float())
        else:
            prod = torch.bmm(torch.tanh(z).bfloat16(), V.bfloat16()).float()
        z = prod + a[:, None] * z + drive
        states.append(z)
    Z = torch.stack(states)
    return Z if last is None else fused._gather_last(Z, last)


@pytest.mark.parametrize("tiled", [True, False])
@pytest.mark.parametrize("with_last", [False, True])
@pytest.mark.parametrize("B, H", [(4, 24), (30, 82), (37, 40)])
def test_bf16_products_are_the_recurrence_in_bfloat16(with_last, tiled, B, H, monkeypatch):
    # tiled on a CPU with AMX-BF16: the tile products (float32 sums, the rows still running,
    # 1-2 tiles of 16 rows per block of 32); else ATen's bfloat16 bmm (sums rounded too)
    monkeypatch.setattr(fused, "NATIVE_TILED", tiled)
    float_sums = tiled and fused.native_available() and fused.native.load().has_amx()
    g = torch.Generator().manual_seed(5)
    steps, K, I = 70, 3, 5  # 70 steps cross the 16-step weight-gradient chunks
    x = torch.randn(steps, K, B, I, generator=g)
    params = [torch.rand(K, I, generator=g), 0.1 * torch.randn(K, H, generator=g),
              0.5 + 0.4 * torch.rand(K, H, generator=g), 0.5 * torch.randn(K, H, H, generator=g) / H ** 0.5,
              torch.randn(K, B, H, generator=g)]  # V contracting: one rounding apart stays apart by one
    last = torch.randint(0, steps, (K, B), generator=g) if with_last else None

    def run(fn):
        inputs = [p.clone().requires_grad_() for p in params]
        out = fn(*inputs)
        weight = torch.randn(out.shape, generator=torch.Generator().manual_seed(1))
        return [out.detach(), *torch.autograd.grad((out * weight).sum(), inputs)]

    def error(a, b):
        return float((a - b).norm() / b.norm())

    got = run(lambda *p: recurrence(x, *p, last, impl="native", precision="bf16"))
    want = run(lambda *p: _bf16_reference(x, *p, last, float_sums))
    fp32 = run(lambda *p: recurrence(x, *p, last, impl="native"))
    # the states: the same roundings; where y sat at a rounding boundary (tanh's last bit) a
    # row's later states differ by a bfloat16 step, so rows are judged, most of them exact
    rows = ((got[0] - want[0]).norm(dim=-1) / want[0].norm(dim=-1)).flatten()
    assert float(rows.median()) < 1e-6 and float(rows.quantile(0.9)) < 1e-5 and float(rows.max()) < 3e-2
    for a, b in zip(got[1:], want[1:]):  # gradients: autograd also sums V's in bfloat16
        assert error(a, b) < 1e-2
    assert error(got[0], fp32[0]) > 1e-4  # bfloat16 was used


def test_bf16_needs_the_compiled_recurrence():
    from model.config import ModelConfig
    from model.errors import ModelError
    with pytest.raises(ModelError, match="--precision bf16 needs the compiled recurrence"):
        ModelConfig(impl="fused", precision="bf16")
