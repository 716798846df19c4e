"""Benchmark of the grounding model's recurrences at the default corpus shape (prints, no asserts).

Shape: batch 30, T = 740 perception steps, P = 25 phonemes, all three modalities, AMTRNN.
Prints, all measured in this run on this machine:

- floors: a naive per-step loop of one 79-unit CTRNN and torch.nn.RNN of that size (us/step);
- forward+backward seconds per batch of the full model (fused recurrence, hand-written BPTT);
- its ratio to a plain per-step reference implementation kept below (autograd, one loop per
  network, timescales recomputed every step);
- its ratio to torch.nn.RNN with the same total units (237 encoder units over T, 147 decoder
  units over P + 1);
- the plain loop with a torch.compile'd cell (compile time and per-batch time, or why not);
- ensemble (10 members as one batched recurrence) versus sequential throughput;
- the CPU (model, vector extensions: avx2, fma, avx512f, amx) and the path each figure took;
- the 10-member batch with the Python loop (impl fused), the compiled loop with ATen's batched
  products, the compiled loop with its own tiled kernels (AVX-512, or AVX2 and FMA) over the
  rows still running (the default), and ``--precision bf16`` with ATen's bfloat16 products
  and with AMX tile products over the running rows, timed in turn in the same run with a
  bare batched-matmul floor (torch.bmm of the encoders' products: per step and encoder y @ V,
  g @ V^T and y^T g over the 10 members), every figure also as a ratio to that floor; sequence
  lengths as in the default corpus (68-100 % of T);
- the 10-split epoch and the projected wall time of the Table 1 protocol (3 models x 10
  splits, phonetic), in float32 and in bf16 (the bf16 batch scaled to the best thread count
  by the 1-thread ratio).

Single-model figures use one thread (a small recurrence does not scale across threads and
spin-waits on a busy core); the ensemble is measured on one thread and on ``--threads``
(default: torch's, i.e. all cores). Run: ``python bench/bench_model.py [--quick] [--no-compile]
[--ensemble-only]``. ATen's and oneDNN's instruction sets are capped from the environment
(``ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2``): run it once with and once without them
to set capped and uncapped figures side by side (the compiled recurrence's own kernels follow
the CPU the extension was built for, not these variables).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from torch import nn

from model import fused as fused_recurrence
from model.config import ModelConfig
from model.ctrnn import CTRNNStack
from model.grounding import GroundingModel

B, T, P = 30, 740, 25
DIMS = {"au": 13, "sm": 16, "vi": 19}


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return statistics.median(times)


def interleaved(*functions, repeats: int) -> list[float]:
    """Median seconds of each function, timed in turn (so that load changes hit all alike)."""
    for fn in functions:
        fn()
    times: list[list[float]] = [[] for _ in functions]
    for _ in range(repeats):
        for fn, out in zip(functions, times):
            tic = time.perf_counter()
            fn()
            out.append(time.perf_counter() - tic)
    return [statistics.median(t) for t in times]


def cpu_summary() -> str:
    """The CPU model, its vector extensions of interest and the ISA caps in effect."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        pass
    have = [f for f in ("avx2", "fma", "avx512f", "amx_tile", "amx_bf16") if f in flags]
    caps = ", ".join(f"{k}={os.environ[k]}" for k in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA")
                     if k in os.environ) or "none"
    return (f"CPU {model}; extensions {' '.join(have) or 'none of avx2/fma/avx512f/amx'}; ATen "
            f"capability {torch.backends.cpu.get_cpu_capability()}; ISA caps from the environment: {caps}")


def bmm_floor(members: int, steps: int):
    """A run of the bare batched products of the encoders' recurrences, fwd+bwd: per step and
    encoder (H = its units) y @ V and g @ V^T ([E, B, H] x [E, H, H]) and y^T g ([E, H, B] x
    [E, B, H]), into preallocated outputs."""
    shapes = [d + 40 + 23 for d in DIMS.values()]
    ops = []
    for H in shapes:
        y, V, w = torch.randn(members, B, H), torch.randn(members, H, H), torch.empty(members, H, H)
        ops.append((y, V, torch.empty(members, B, H), torch.empty(members, B, H), w, y.transpose(1, 2)))

    def run():
        for _ in range(steps):
            for y, V, z, g, w, yt in ops:
                torch.bmm(y, V, out=z)
                torch.bmm(z, V, out=g)
                torch.bmm(yt, g, out=w)
    return run


def make_batch(members: int, steps: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    streams = {m: torch.randn(members, B, steps, d, generator=g) for m, d in DIMS.items()}
    # sequence lengths as in the default corpus (504-747 steps of at most 747: 68-100 % of the
    # longest), the longest row of every member at the full length
    lengths = torch.randint(int(0.68 * steps), steps + 1, (members, B), generator=g)
    lengths[:, 0] = steps
    targets = torch.randint(0, 44, (members, B, P), generator=g)
    return streams, lengths, targets


def fused_step(model: GroundingModel, streams, lengths, targets):
    def run():
        model.zero_grad(set_to_none=True)
        out = model(streams, lengths, P)
        loss = nn.functional.cross_entropy(out.io.reshape(-1, 44), targets.reshape(-1))
        loss.backward()
    return run


# ----------------------------------------------------------------- plain per-step reference
def plain_network(stack: CTRNNStack, x: torch.Tensor | None, z0: torch.Tensor, steps: int,
                  cell=None) -> torch.Tensor:
    """The update written naively: every step recomputes tau and the masked weights."""
    W, b = stack.W[0], stack.b[0]
    U = stack.U[0] if stack.U is not None else torch.zeros_like(b)
    z = z0
    states = []
    for t in range(steps):
        inp = torch.zeros_like(z)
        if x is not None:
            inp = torch.cat([x[:, t], torch.zeros(z.shape[0], z.shape[1] - x.shape[2])], dim=1)
        if cell is None:
            tau = 1.0 + torch.exp(U + torch.log(stack.tau0 - 1.0))
            y = torch.tanh(z)
            z = (1.0 - 1.0 / tau) * z + (1.0 / tau) * (inp + y @ (W * stack.mask).T + b)
        else:
            z = cell(z, inp, W, b, U, stack.tau0, stack.mask)
        states.append(z)
    return torch.stack(states, 1)


def plain_cell(z, inp, W, b, U, tau0, mask):
    tau = 1.0 + torch.exp(U + torch.log(tau0 - 1.0))
    return (1.0 - 1.0 / tau) * z + (1.0 / tau) * (inp + torch.tanh(z) @ (W * mask).T + b)


def plain_step(model: GroundingModel, streams, lengths, targets, cell=None):
    def run():
        model.zero_grad(set_to_none=True)
        cscs = []
        for m, stack in model.encoders.items():
            Z = plain_network(stack, streams[m][0], torch.zeros(B, stack.n_units), T, cell)
            cscs.append(Z[:, -1, -12:])
        ca = torch.cat(cscs, 1) @ model.assembly_W[0] + model.assembly_b[0]
        dec = model.decoder
        z0 = torch.cat([torch.zeros(B, dec.n_units - 12), ca], 1)
        Z = plain_network(dec, None, z0, P + 1, cell)[:, 1:, :44]
        loss = nn.functional.cross_entropy(Z.reshape(-1, 44), targets[0].reshape(-1))
        loss.backward()
    return run


def floors(repeats: int, steps: int) -> tuple[float, float]:
    """us/step of a naive 79-unit CTRNN loop and torch.nn.RNN(79), batch 30, fwd+bwd."""
    H = 79
    W = nn.Parameter(torch.randn(H, H) * 0.1)
    b = nn.Parameter(torch.zeros(H))
    x = torch.randn(B, steps, H)

    def naive():
        z = torch.zeros(B, H)
        out = []
        for t in range(steps):
            z = 0.5 * z + 0.5 * (x[:, t] + torch.tanh(z) @ W.T + b)
            out.append(z)
        torch.stack(out, 1).sum().backward()

    rnn = nn.RNN(16, H, batch_first=True)
    xr = torch.randn(B, steps, 16)

    def torch_rnn():
        rnn.zero_grad()
        rnn(xr)[0].sum().backward()
    return timed(naive, repeats) / steps * 1e6, timed(torch_rnn, repeats) / steps * 1e6


def nn_rnn_same_units(repeats: int) -> float:
    enc = nn.RNN(sum(DIMS.values()), sum(DIMS.values()) + 3 * (40 + 23), batch_first=True)
    dec = nn.RNN(44, 44 + 80 + 23, batch_first=True)
    x = torch.randn(B, T, sum(DIMS.values()))
    xd = torch.zeros(B, P + 1, 44)

    def run():
        enc.zero_grad(), dec.zero_grad()
        out, h = enc(x)
        h0 = torch.cat([torch.zeros(1, B, 147 - 12), h[..., -12:]], -1)
        (out.mean() + dec(xd, h0)[0].sum()).backward()
    return timed(run, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile probe")
    parser.add_argument("--members", type=int, default=10, help="ensemble size (default 10)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--ensemble-only", action="store_true",
                        help="only the 10-member paths in float32 against the matmul floor (minutes)")
    args = parser.parse_args()
    threads = args.threads or torch.get_num_threads()
    torch.set_num_threads(1)  # single-model figures: one thread (small ops do not scale)
    torch.set_flush_denormal(True)  # as training does (model.protocol.train_run)
    repeats = 1 if args.quick else 3
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, single-model figures on 1 thread, ensemble also on "
          f"{threads}; batch {B}, T {T}, P {P}")
    print(cpu_summary())
    native_module = fused_recurrence.native.load() if fused_recurrence.native_available() else None
    isa = native_module.tiled_isa() if native_module else ""
    has_amx = bool(native_module and native_module.has_amx())
    print(f"compiled recurrence: {'built' if native_module else 'not available'}; tiled float32 kernels: "
          f"{isa or 'none for this CPU (the tiled figure is ATen again)'}; AMX tile products: "
          f"{'yes' if has_amx else 'no'}")
    config = ModelConfig(variant="amtrnn")  # impl native: the compiled loop (model/native)
    if args.ensemble_only:
        ensemble_paths(config, args.members, repeats + 2, isa)
        return

    naive_us, rnn_us = floors(repeats, 200)
    print(f"floor: naive 79-unit CTRNN loop fwd+bwd {naive_us:.0f} us/step "
          f"(DESIGN.md: ~130); torch.nn.RNN(79) {rnn_us:.0f} us/step (DESIGN.md: ~90)")

    single = GroundingModel(config, [0])
    s1, l1, t1 = make_batch(1, T)
    fused = timed(fused_step(single, s1, l1, t1), repeats)
    print(f"full model (fused recurrence + hand-written BPTT): {fused:.3f} s per batch fwd+bwd "
          f"({fused / T * 1e6:.0f} us per perception step)")

    plain = timed(plain_step(single, s1, l1, t1), max(1, repeats - 1))
    print(f"plain per-step reference: {plain:.3f} s per batch -> fused is {plain / fused:.1f}x faster "
          f"(target >= 3x)")

    rnn = nn_rnn_same_units(repeats)
    print(f"torch.nn.RNN, same total units (237 over T, 147 over P+1): {rnn:.3f} s per batch -> "
          f"fused / nn.RNN time ratio {fused / rnn:.2f}")

    if not args.no_compile:
        try:
            compiled = torch.compile(plain_cell, dynamic=False)
            tic = time.perf_counter()
            plain_step(single, s1, l1, t1, cell=compiled)()
            first = time.perf_counter() - tic
            comp = timed(plain_step(single, s1, l1, t1, cell=compiled), max(1, repeats - 1))
            print(f"plain loop with torch.compile'd cell: first call (compile) {first:.1f} s, then "
                  f"{comp:.3f} s per batch ({plain / comp:.2f}x the plain loop, "
                  f"{comp / fused:.2f}x the fused time)")
        except Exception as exc:  # noqa: BLE001 - report whatever the compiler raised
            print(f"torch.compile of the cell failed here ({type(exc).__name__}: "
                  f"{str(exc).splitlines()[0][:120]}); the fused path needs no compiler")

    E = args.members
    ensemble = GroundingModel(config, list(range(E)))
    se, le, te = make_batch(E, T)
    torch.set_num_threads(1)
    sequential = E * timed(fused_step(single, s1, l1, t1), repeats)
    ens1 = timed(fused_step(ensemble, se, le, te), max(1, repeats - 1))
    print(f"ensemble of {E} members, 1 thread: {ens1:.3f} s per batch-of-batches vs sequential "
          f"{sequential:.3f} s (1 thread) -> throughput {sequential / ens1:.2f}x (target >= 5x)")
    python_loop = GroundingModel(dataclasses.replace(config, impl="fused"), list(range(E)))
    bf16 = GroundingModel(dataclasses.replace(config, precision="bf16"), list(range(E)))

    def tiled(flag: bool, step):
        def run():
            fused_recurrence.NATIVE_TILED = flag
            step()
        return run

    old, aten, new, aten_bf16, low, floor = interleaved(
        fused_step(python_loop, se, le, te), tiled(False, fused_step(ensemble, se, le, te)),
        tiled(True, fused_step(ensemble, se, le, te)), tiled(False, fused_step(bf16, se, le, te)),
        tiled(True, fused_step(bf16, se, le, te)), bmm_floor(E, T), repeats=repeats + 2)
    fused_recurrence.NATIVE_TILED = True
    print(f"ensemble of {E} members, 1 thread, interleaved, lengths {int(le.min())}-{T}; bare bmm floor "
          f"(encoders' products, all rows) {floor:.3f} s: Python loop (impl fused) {old:.3f} s "
          f"({old / floor:.2f}x the floor); compiled with ATen's products {aten:.3f} s ({aten / floor:.2f}x) "
          f"-> {old / aten:.2f}x; compiled, tiled {isa or 'none: ATen again'} kernels over the running "
          f"rows (default) {new:.3f} s ({new / floor:.2f}x) -> {old / new:.2f}x")
    print(f"  --precision bf16: ATen's bfloat16 products over all rows {aten_bf16:.3f} s "
          f"({aten_bf16 / floor:.2f}x the floor) -> {old / aten_bf16:.2f}x; AMX tile products over the "
          f"running rows{'' if has_amx else ' (no AMX here: ATen again)'} {low:.3f} s ({low / floor:.2f}x) "
          f"-> {old / low:.2f}x (target >= 2x)")
    best, best_threads = ens1, 1
    if threads > 1:
        torch.set_num_threads(threads)
        ensn = timed(fused_step(ensemble, se, le, te), max(1, repeats - 1))
        print(f"ensemble of {E} members, {threads} threads: {ensn:.3f} s -> throughput "
              f"{sequential / ensn:.2f}x the 1-thread sequential run")
        if ensn < best:
            best, best_threads = ensn, threads
    torch.set_num_threads(best_threads)
    flop = E * (2 * B * 82 * 82 * 3 * T) * 3  # fwd + bwd + weight-gradient matmuls
    print(f"  matmul work {flop / 1e9:.1f} GFLOP per batch-of-batches -> {flop / best / 1e9:.0f} "
          f"GFLOP/s achieved ({best_threads} thread{'s' if best_threads > 1 else ''})")
    with torch.no_grad():
        forward_only = timed(lambda: ensemble(se, le, P), 1)
        forward_bf16 = timed(lambda: bf16(se, le, P), 1)
    for name, batch_s, fwd_s in (("fp32", best, forward_only), ("bf16", low * best / new, forward_bf16)):
        epoch = epoch_seconds(batch_s, fwd_s)
        print(f"  {name}: the 10-split epoch (180 train + 30 validation pairs per split at T={T}): {epoch:.2f} s")
        for epochs in (500, 5000):
            hours = 3 * epochs * epoch / 3600
            print(f"  {name}: projected Table 1 (3 models x 10 splits, phonetic, 240 pairs, T={T}), {epochs} "
                  f"epochs without early stopping: {hours:.2f} h ({best_threads} thread(s))")


def ensemble_paths(config: ModelConfig, E: int, repeats: int, isa: str) -> None:
    """The 10-member batch in float32 on each path, interleaved with the bare matmul floor."""
    torch.set_num_threads(1)
    ensemble = GroundingModel(config, list(range(E)))
    python_loop = GroundingModel(dataclasses.replace(config, impl="fused"), list(range(E)))
    se, le, te = make_batch(E, T)

    def tiled(flag: bool, step):
        def run():
            fused_recurrence.NATIVE_TILED = flag
            step()
        return run

    old, aten, new, floor = interleaved(
        fused_step(python_loop, se, le, te), tiled(False, fused_step(ensemble, se, le, te)),
        tiled(True, fused_step(ensemble, se, le, te)), bmm_floor(E, T), repeats=repeats)
    fused_recurrence.NATIVE_TILED = True
    print(f"ensemble of {E} members, 1 thread, float32, interleaved, medians of {repeats}, lengths "
          f"{int(le.min())}-{T}; bare bmm floor (encoders' products, all rows) {floor:.3f} s:")
    for name, seconds in (("Python loop (impl fused)", old), ("compiled, ATen's products", aten),
                          (f"compiled, tiled {isa or 'none: ATen again'} kernels over the running rows", new)):
        print(f"  {name}: {seconds:.3f} s -> {seconds / floor:.2f}x the floor, "
              f"{old / seconds:.2f}x faster than the Python loop")
    with torch.no_grad():
        forward_only = timed(lambda: ensemble(se, le, P), 1)
    print(f"  the 10-split epoch on the default path: {epoch_seconds(new, forward_only):.2f} s")


def epoch_seconds(batch_s: float, forward_only_s: float, n_train: int = 180, n_val: int = 30) -> float:
    """Seconds of one epoch of the 10-split ensemble: 240 EMIL pairs, 75 / 12.5 % per split."""
    return (n_train / B) * batch_s + (n_val / B) * forward_only_s


if __name__ == "__main__":
    main()
