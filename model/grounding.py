"""The grounding model of Heinrich et al. 2020 (Figure 1) for an ensemble of members.

- one *context abstraction* network per input modality (au, sm, vi), each [IO, 40, 23] with
  tau0 [2, 20, 700]; its output is the internal state z of the last ``csc`` Cs units at each
  sequence's own last step (padding after it cannot change the result);
- a dense *cell assembly* from the concatenated Csc of all encoders to the decoder's ``csc``
  units (linear, as in the reference code);
- a *context bias* decoder [44, 80, 23] with tau0 [2, 5, 50]: zero input, all initial
  states zero except its Csc units, whose initial z is the cell assembly (and y0 = tanh(z0));
  its IO units' internal states at every step are the output (logits for the phonetic
  symbols). IO does not hear Cs, so the context reaches IO one step late (through Cf): the
  first IO state is the same for every input. With ``decoder_start="lead"`` the decoder
  therefore runs ``decoder_lead`` (default 1) steps before its first output step;
  ``decoder_start="reference"`` (default) is the authors' code: initial activations y0 = 0 (z0 as
  above) and the first step is the first output, so the first two outputs cannot depend
  on the input (IO hears the context only through Cf, which hears it one step late).
  ``decoder_start="zero-lead"`` keeps y0 = 0 and runs ``decoder_lead + 1`` steps before
  the first output, so that every output can depend on the input.
- beyond the paper: ``decoder_context="every-step"`` (the default) adds a learned projection
  of the cell assembly to every decoder unit's input at every step (zero at the start, so
  training starts from the paper's decoder), and ``decoder_feedback="previous"`` lets the
  IO units hear the previous output symbol; ``decoder_context="word-slot"`` speaks word by
  word: a projection of the cell assembly per word slot (``WORD_SLOTS``, the label's words)
  drives every unit while that word is said, and after each word separator the decoder
  starts afresh (state z0, activations 0) in the next slot; all three run the decoder as a
  plain autograd loop;
- input standardisation (``input_norm="standard"``, default): each member's streams are
  shifted and scaled per dimension by its training rows' statistics (buffers
  ``input_mean_<m>`` and ``input_scale_<m>``, set by :meth:`set_input_statistics`;
  see ``model.input_norm``).

All modalities' encoders of all members run as one fused recurrence: each network is padded
to a common layout [IO_max, Cf_max, Cs_max] (padding units have zero weights, zero input and
zero gain, so they stay exactly 0) and the stack of E x M networks is one batched loop.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from collect.language import MAX_WORDS
from model import native
from model.config import ModelConfig
from model.ctrnn import CTRNNStack
from model.fused import native_available, recurrence
from model.noise import NoiseDraw
from model.targets import phonetic_coding

WORD_SLOTS = MAX_WORDS  # a label's words: the action, then up to three of the object's name


@dataclass
class GroundingOutput:
    """``io`` [E, B, steps, D] decoder IO internal states; ``csc_in`` [E, M, B, csc] encoder
    contexts; ``csc_out`` [E, B, csc] the cell assembly (the decoder's initial Csc)."""

    io: torch.Tensor
    csc_in: torch.Tensor
    csc_out: torch.Tensor


class GroundingModel(nn.Module):
    """Encoders + cell assembly + decoder for ``len(seeds)`` independent members.

    Member ``e`` is initialised from ``torch.Generator().manual_seed(seeds[e])`` alone, so a
    member of an ensemble starts exactly like a single model built with that seed.
    """

    def __init__(self, config: ModelConfig, seeds: list[int]):
        super().__init__()
        self.config = config
        self.seeds = [int(s) for s in seeds]
        generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.encoders = nn.ModuleDict({
            m: CTRNNStack(config.encoder_sizes(m), config.encoder_tau0, config.variant, generators)
            for m in config.modalities})
        n_in = config.csc * len(config.modalities)
        weights = []
        for g in generators:
            w = torch.empty(config.csc, n_in)
            nn.init.xavier_uniform_(w, generator=g)
            weights.append(w.T)
        self.assembly_W = nn.Parameter(torch.stack(weights))  # [E, n_in, csc]
        self.assembly_b = nn.Parameter(torch.zeros(len(self.seeds), config.csc))
        self.decoder = CTRNNStack(config.decoder_sizes(), config.decoder_tau0, config.variant,
                                  generators)
        if config.decoder_context == "every-step":  # zero: training starts from the paper's model
            self.context_W = nn.Parameter(torch.zeros(len(self.seeds), config.csc, self.decoder.n_units))
        elif config.decoder_context == "word-slot":  # zero: a word starts hearing z0's Csc only
            self.slot_W = nn.Parameter(torch.zeros(len(self.seeds), WORD_SLOTS, config.csc,
                                                   self.decoder.n_units))
        for m in config.modalities:  # identity until set_input_statistics
            dim = config.encoder_sizes(m)[0]
            self.register_buffer(f"input_mean_{m}", torch.zeros(len(self.seeds), dim))
            self.register_buffer(f"input_scale_{m}", torch.ones(len(self.seeds), dim))
        self._build_layout()

    # ------------------------------------------------------------------ input standardisation
    @property
    def member_buffer_names(self) -> tuple[str, ...]:
        """Buffers with one row per member (sliced with the parameters for member subsets)."""
        return tuple(f"input_{kind}_{m}" for m in self.config.modalities
                     for kind in ("mean", "scale"))

    def set_input_statistics(self, stats: dict) -> None:
        """Set each modality's per-member mean and standard deviation ([E, d] arrays)."""
        with torch.no_grad():
            for m in self.config.modalities:
                mean, std = stats[m]
                getattr(self, f"input_mean_{m}").copy_(torch.as_tensor(mean))
                getattr(self, f"input_scale_{m}").copy_(1.0 / torch.as_tensor(std))

    def _standardise(self, modality: str, x: torch.Tensor) -> torch.Tensor:
        if self.config.input_norm == "none":
            return x
        mean = getattr(self, f"input_mean_{modality}")[:, None, None, :]
        scale = getattr(self, f"input_scale_{modality}")[:, None, None, :]
        return (x - mean) * scale

    # ------------------------------------------------------------------ padded encoder layout
    def _build_layout(self) -> None:
        sizes = {m: enc.sizes for m, enc in self.encoders.items()}
        widths = [max(s[k] for s in sizes.values()) for k in range(3)]
        self.padded_units = sum(widths)
        self.io_width = widths[0]
        starts = [0, widths[0], widths[0] + widths[1]]
        for m, s in sizes.items():
            index = torch.cat([starts[k] + torch.arange(s[k]) for k in range(3)])
            self.register_buffer(f"_index_{m}", index, persistent=False)

    def unit_index(self, modality: str) -> torch.Tensor:
        """Positions of a modality's real units inside the padded layout."""
        return getattr(self, f"_index_{modality}")

    @property
    def n_members(self) -> int:
        """Members in this forward (the parameters' leading axis; may be a slice of seeds)."""
        return int(self.assembly_W.shape[0])

    def _padded_coefficients(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        E, M, H = self.n_members, len(self.encoders), self.padded_units
        ref = self.assembly_W
        A = ref.new_zeros(E, M, H)
        C = ref.new_zeros(E, M, H)
        Bias = ref.new_zeros(E, M, H)
        V = ref.new_zeros(E, M, H, H)
        for i, (m, enc) in enumerate(self.encoders.items()):
            idx = self.unit_index(m)
            a, c, v = enc.coefficients()
            A[:, i, idx] = a
            C[:, i, idx] = c
            Bias[:, i, idx] = enc.b
            V[:, i, idx[:, None], idx[None, :]] = v
        return A, C, Bias, V

    # ------------------------------------------------------------------------------ forward
    def encoder_inputs(self, streams: dict[str, torch.Tensor]) -> torch.Tensor:
        """Each modality's [E, B, T, d] stream on the IO block: [T, E*M, B, IO_max]."""
        first = streams[self.config.modalities[0]]
        E, B, T, _ = first.shape
        if self.config.impl == "native" and native_available() and first.dtype == torch.float32:
            standard = self.config.input_norm != "none"
            stats = [[getattr(self, f"input_{kind}_{m}") for m in self.encoders] if standard else []
                     for kind in ("mean", "scale")]
            return native.load().encoder_inputs([streams[m] for m in self.encoders], *stats, self.io_width)
        X = first.new_empty(T, E, len(self.encoders), B, self.io_width)
        for i, m in enumerate(self.encoders):
            x = self._standardise(m, streams[m])
            X[:, :, i, :, :x.shape[-1]] = x.permute(2, 0, 1, 3)
            X[:, :, i, :, x.shape[-1]:] = 0.0  # a narrower modality's padding (a full fill: 50 MB)
        return X.reshape(T, E * len(self.encoders), B, self.io_width)

    def encode(self, streams: dict[str, torch.Tensor], lengths: torch.Tensor,
               all_states: bool = False, noise: NoiseDraw | None = None) -> torch.Tensor:
        """Encoder contexts [E, M, B, csc] (or, with ``all_states``, z [E, M, B, T, H_pad]).

        ``streams[m]`` is [E, B, T, dim_m] (zero padded), ``lengths`` [E, B] in 1..T;
        ``noise``: training-time jitter of the standardised inputs (``model.noise``).
        """
        E, M, H = self.n_members, len(self.encoders), self.padded_units
        X = self.encoder_inputs(streams)
        T, B = X.shape[0], X.shape[2]
        jitter = noise.inputs((T, M, B, self.io_width)) if noise is not None else None
        if jitter is not None:  # padding units have zero gain: their jitter cannot reach a state
            X = X + jitter.permute(1, 0, 2, 3, 4).reshape(T, E * M, B, self.io_width)
        A, C, Bias, V = self._padded_coefficients()
        A, C, V = A.reshape(E * M, H), C.reshape(E * M, H), V.reshape(E * M, H, H)
        cb = C * Bias.reshape(E * M, H)
        cx = C[:, :self.io_width]
        z0 = X.new_zeros(E * M, B, H)
        if all_states:
            Z = recurrence(X, cx, cb, A, V, z0, **self._kernel)
            return Z.reshape(T, E, M, B, H).permute(1, 2, 3, 0, 4)
        last = (lengths.to(torch.long) - 1)[:, None, :].expand(E, M, B).reshape(E * M, B)
        Zlast = recurrence(X, cx, cb, A, V, z0, last, **self._kernel).reshape(E, M, B, H)
        csc = self.config.csc
        return torch.stack([Zlast[:, i][..., self.unit_index(m)[-csc:]]
                            for i, m in enumerate(self.encoders)], dim=1)

    def assemble(self, csc_in: torch.Tensor) -> torch.Tensor:
        """The cell assembly: [E, M, B, csc] -> [E, B, csc]."""
        E, M, B, csc = csc_in.shape
        flat = csc_in.permute(0, 2, 1, 3).reshape(E, B, M * csc)
        return torch.baddbmm(self.assembly_b[:, None, :], flat, self.assembly_W)

    @property
    def _kernel(self) -> dict:
        return {"impl": self.config.impl, "precision": self.config.precision}

    @property
    def decoder_lead_steps(self) -> int:
        """Decoder steps before the first output (0 with the reference start)."""
        start, lead = self.config.decoder_start, self.config.decoder_lead
        return {"lead": lead, "reference": 0, "zero-lead": lead + 1}[start]

    def decode(self, csc_out: torch.Tensor, steps: int, all_states: bool = False,
               teacher: torch.Tensor | None = None) -> torch.Tensor:
        """Decoder IO states [E, B, steps, D] from the Csc initial state [E, B, csc]
        (or, with ``all_states``, every unit's z [E, B, lead + steps, H], lead steps first).
        ``teacher`` [E, B, >= steps] (symbols, -1 padded): with ``decoder_feedback="previous"``
        the symbols fed back in training; None: the decoder's own."""
        E, B, csc = csc_out.shape
        a, c, V = self.decoder.coefficients()
        cb = c * self.decoder.b
        H = self.decoder.n_units
        lead = self.decoder_lead_steps
        z0 = torch.cat([csc_out.new_zeros(E, B, H - csc), csc_out], dim=-1)
        if self.config.decoder_context != "initial" or self.config.decoder_feedback != "none":
            Z = self._decode_loop(csc_out, z0, a, c, cb, V, lead, steps, teacher)
        elif self.config.decoder_start == "lead":
            Z = recurrence(None, None, cb, a, V, z0, steps=lead + steps, **self._kernel)
        else:  # y0 = 0: the first step hears no activation, only the leak and the bias
            z1 = a[:, None, :] * z0 + cb[:, None, :]
            total = lead + steps
            rest = [recurrence(None, None, cb, a, V, z1, steps=total - 1, **self._kernel)] \
                if total > 1 else []
            Z = torch.cat([z1[None], *rest])
        Z = Z.permute(1, 2, 0, 3)
        return Z if all_states else Z[:, :, lead:, :self.config.output_dim]

    def _decode_loop(self, csc_out, z0, a, c, cb, V, lead: int, steps: int,
                     teacher: torch.Tensor | None) -> torch.Tensor:
        """The decoder as a plain autograd loop (its few steps are cheap beside the encoders),
        for the variants beyond the paper's: with ``decoder_context="every-step"`` each unit's
        input gains ``csc_out @ context_W`` at every step; with ``decoder_feedback="previous"``
        the IO units hear, from the second output on, the one-hot symbol of the output before
        (``teacher``'s, else the decoder's own argmax); with ``decoder_context="word-slot"`` an
        output after a separator (``teacher``'s, else its own) starts the next word: the state
        goes back to ``z0`` with zero activations and the drive to the next slot's projection.
        States [lead + steps, E, B, H], the decoder start as above."""
        drive = cb[:, None, :]
        if self.config.decoder_context == "every-step":
            drive = drive + c[:, None, :] * torch.bmm(csc_out, self.context_W)
        slotted = self.config.decoder_context == "word-slot"
        if slotted:  # [E, B, slots, H]: each slot's drive
            slot_drives = cb[:, None, None, :] + c[:, None, None, :] * torch.einsum(
                "ebc,ekch->ebkh", csc_out, self.slot_W)
            slot = torch.zeros(csc_out.shape[:2], dtype=torch.long, device=csc_out.device)
            drive = slot_drives[:, :, 0]
            separator = phonetic_coding().separator
        feedback = self.config.decoder_feedback == "previous"
        D = self.config.output_dim
        gain = c[:, None, :D]
        a3 = a[:, None, :]
        z = z0
        states = []
        for t in range(lead + steps):
            k = t - lead  # the output step this is
            fresh = None
            if slotted and k >= 1:
                said = teacher[:, :, k - 1] if teacher is not None else states[-1][..., :D].argmax(-1)
                fresh = said == separator
                slot = torch.clamp(slot + fresh.to(torch.long), max=WORD_SLOTS - 1)
                drive = torch.gather(slot_drives, 2, slot[:, :, None, None].expand(
                    -1, -1, 1, slot_drives.shape[-1]))[:, :, 0]
            if t == 0 and self.config.decoder_start != "lead":
                z = a3 * z + drive  # y0 = 0: the first step hears no activation
            else:
                z_next = a3 * z + drive + torch.bmm(torch.tanh(z), V)
                if fresh is not None:  # a new word starts as the utterance did: z0, y0 = 0
                    z_next = torch.where(fresh[..., None], a3 * z0 + drive, z_next)
                z = z_next
            if feedback and k >= 1:
                if teacher is not None:
                    prev = teacher[:, :, k - 1]
                    heard = nn.functional.one_hot(prev.clamp(min=0), D).to(z.dtype) * (prev >= 0)[..., None]
                else:
                    heard = nn.functional.one_hot(states[-1][..., :D].argmax(-1), D).to(z.dtype)
                z = torch.cat([z[..., :D] + gain * heard, z[..., D:]], dim=-1)
            states.append(z)
        return torch.stack(states)

    def forward(self, streams: dict[str, torch.Tensor], lengths: torch.Tensor,
                steps: int | None = None, noise: NoiseDraw | None = None,
                teacher: torch.Tensor | None = None) -> GroundingOutput:
        csc_in = self.encode(streams, lengths, noise=noise)
        csc_out = self.assemble(csc_in)
        jitter = noise.context(tuple(csc_out.shape[1:])) if noise is not None else None
        if jitter is not None:
            csc_out = csc_out + jitter
        io = self.decode(csc_out, self.config.output_steps if steps is None else steps, teacher=teacher)
        return GroundingOutput(io=io, csc_in=csc_in, csc_out=csc_out)

    # ------------------------------------------------------------------- timescales, members
    def timescales(self) -> dict[str, torch.Tensor]:
        """Current tau per network: {'au': [E, H_au], ..., 'decoder': [E, H_dec]}."""
        taus = {m: enc.taus() for m, enc in self.encoders.items()}
        taus["decoder"] = self.decoder.taus()
        return taus

    def networks(self) -> dict[str, CTRNNStack]:
        nets = dict(self.encoders.items())
        nets["decoder"] = self.decoder
        return nets

    def member_state(self, e: int) -> dict[str, torch.Tensor]:
        """The state dict of member ``e`` alone (leading axis of size 1), detached copies."""
        return {k: v[e:e + 1].detach().clone() for k, v in self.state_dict().items()}
