"""Configuration of the grounding model and of a training run, with JSON round trips.

Defaults are the paper's (Figure 1 and section 3): encoders [IO, 40, 23] with tau0
[2, 20, 700], decoder [44, 80, 23] with tau0 [2, 5, 50], 12 Csc units everywhere; RMSprop
with learning rate 0.01, batch 30, at most 5000 epochs, early stopping on validation loss,
10 random 75/12.5/12.5 % sub-samplings. Beyond the paper: the hold-out protocol of the
sub-samplings (``holdout``, :mod:`model.splits`), and the re-initialisation of a split that
stalls on the verb plateau (``restarts``, :func:`model.protocol.stall_line`).
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from collect.packed import MODALITIES, STREAM_DIMS
from model.ctrnn import VARIANTS
from model.errors import ModelError
from model.fused import IMPLEMENTATIONS, PRECISIONS
from model.input_norm import INPUT_NORMS
from model.noise import check_sigma
from model.splits import check_holdout

REPRESENTATIONS: tuple[str, ...] = ("phonetic", "word")
LOSSES: tuple[str, ...] = ("ce", "mse")
# How the decoder starts: "lead" (y0 = tanh(z0), decoder_lead steps before the first output),
# "reference" (the authors' code: y0 = 0, the first step is the first output) or "zero-lead"
# (y0 = 0 as in the authors' code, then decoder_lead + 1 steps before the first output: the
# zero activations hold the context back one step more).
DECODER_STARTS: tuple[str, ...] = ("lead", "reference", "zero-lead")
# What the decoder hears of the cell assembly: "initial" (the paper's: its Csc units' initial
# state only), "every-step" (the word representation's default: also a learned projection of
# it added to every unit's input at every step, initialised at zero, so training starts from
# the paper's model; docs/results.md: +16 points on unseen pairs, +5 on the paper's split, no
# stalled split) or "word-slot" (the phonetic representation's default, at least as good under
# all three hold-outs in docs/results.md: the decoder speaks word by word, a learned
# projection of the cell assembly per word slot, the label's k-th word, heard at every step
# of that word, and the decoder's state started afresh after each word separator, the
# target's in training and its own when it speaks; phonetic representation only): a word
# depends on the cell assembly and its slot, not on the words said before it, so known words
# can be said in a new combination.
DECODER_CONTEXTS: tuple[str, ...] = ("initial", "every-step", "word-slot")
DEFAULT_DECODER_CONTEXT: dict[str, str] = {"phonetic": "word-slot", "word": "every-step"}
# What the decoder hears of its own output: "none" (the paper's: zero input) or "previous"
# (the symbol of the step before on its IO units' inputs: the target's in training, its own
# argmax when it speaks; phonetic representation only).
DECODER_FEEDBACKS: tuple[str, ...] = ("none", "previous")
# What early stopping watches on the validation part: "loss" (the paper's: the weights of the
# lowest validation loss are kept) or "accuracy" (the default: those of the highest validation
# phoneme accuracy, ties to the lower loss). On held-out objects the loss is lowest after 20-40
# epochs, while the accuracy still rises for 100 more: the model grows sure of the training
# objects' words, and wrong words cost more loss than they cost accuracy.
SELECTIONS: tuple[str, ...] = ("loss", "accuracy")
# The order the decoder says a label's words in (OutputCoding.word_order): "label" (the
# paper's) or "noun-first" (the verb, then the object's words last to first: the noun is
# always the second word, so a word-slot decoder has one slot for nouns whatever the name's
# length); scored in the label's order either way. Phonetic representation only.
WORD_ORDERS: tuple[str, ...] = ("label", "noun-first")


def default_context(representation: str) -> str:
    """The decoder context a ``representation`` trains with unless told otherwise."""
    return DEFAULT_DECODER_CONTEXT.get(representation, "every-step")


def context_for(representation: str, context: str) -> str:
    """``context`` where ``representation`` can have it, else that representation's default
    (a table's word rows get every-step where its phonetic rows speak by word slot)."""
    if context == "word-slot" and representation != "phonetic":
        return default_context(representation)
    return context


def parse_modalities(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """``"au,sm,vi"`` -> ('au', 'sm', 'vi') in canonical order; a clear error otherwise."""
    items = text.split(",") if isinstance(text, str) else list(text)
    items = [m.strip() for m in items if m.strip()]
    if not items:
        raise ModelError(f"no modality given; allowed: {', '.join(MODALITIES)} (comma separated)")
    for m in items:
        if m not in MODALITIES:
            raise ModelError(f"unknown modality {m!r}; allowed: {', '.join(MODALITIES)}")
    if len(set(items)) != len(items):
        raise ModelError(f"modality listed twice in {','.join(items)!r}")
    return tuple(m for m in MODALITIES if m in items)


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a :class:`model.grounding.GroundingModel`."""

    variant: str = "amtrnn"
    modalities: tuple[str, ...] = MODALITIES
    representation: str = "phonetic"
    output_dim: int = 44
    output_steps: int = 25
    loss: str = "ce"
    encoder_hidden: tuple[int, int] = (40, 23)
    encoder_tau0: tuple[float, float, float] = (2.0, 20.0, 700.0)
    decoder_hidden: tuple[int, int] = (80, 23)
    decoder_tau0: tuple[float, float, float] = (2.0, 5.0, 50.0)
    csc: int = 12
    decoder_lead: int = 1
    decoder_start: str = "zero-lead"  # the verb from the first output on (docs/results.md)
    decoder_context: str | None = None  # DECODER_CONTEXTS; None: the representation's default
    # (DEFAULT_DECODER_CONTEXT); a stored config without it: "initial"
    decoder_feedback: str = "none"  # DECODER_FEEDBACKS
    word_order: str = "label"  # WORD_ORDERS
    input_norm: str = "standard"
    impl: str = "native"  # the C++ loop (model/native); "fused" where it cannot be built
    precision: str = "fp32"  # "bf16": the recurrences' products in bfloat16 (impl native only);
    # the command line's default is "auto" (model.fused.resolve_precision: bf16 on AMX tiles)

    def __post_init__(self) -> None:
        object.__setattr__(self, "modalities", parse_modalities(self.modalities))
        if self.decoder_context is None:
            object.__setattr__(self, "decoder_context", default_context(self.representation))
        for name in ("encoder_hidden", "decoder_hidden", "encoder_tau0", "decoder_tau0"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        self.validate()

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise ModelError(f"unknown model {self.variant!r}; allowed: {', '.join(VARIANTS)}")
        if self.representation not in REPRESENTATIONS:
            raise ModelError(f"unknown representation {self.representation!r}; allowed: "
                             f"{', '.join(REPRESENTATIONS)}")
        if self.loss not in LOSSES:
            raise ModelError(f"unknown loss {self.loss!r}; allowed: {', '.join(LOSSES)}")
        if self.representation == "word" and self.loss != "mse":
            raise ModelError("the word representation trains with --loss mse (regression onto "
                             "word vectors); softmax cross-entropy needs the phonetic one")
        if self.impl not in IMPLEMENTATIONS:
            raise ModelError(f"unknown implementation {self.impl!r}; allowed: "
                             f"{', '.join(IMPLEMENTATIONS)}")
        if self.precision not in PRECISIONS:
            raise ModelError(f"unknown precision {self.precision!r}; allowed: {', '.join(PRECISIONS)}")
        if self.precision == "bf16" and self.impl != "native":
            raise ModelError(f"--precision bf16 needs the compiled recurrence (impl native), not {self.impl!r}")
        if self.csc > self.encoder_hidden[1] or self.csc > self.decoder_hidden[1]:
            raise ModelError(f"csc ({self.csc}) cannot exceed the Cs layer sizes")
        if self.decoder_start not in DECODER_STARTS:
            raise ModelError(f"unknown decoder start {self.decoder_start!r}; allowed: "
                             f"{', '.join(DECODER_STARTS)}")
        if self.decoder_context not in DECODER_CONTEXTS:
            raise ModelError(f"unknown decoder context {self.decoder_context!r}; allowed: "
                             f"{', '.join(DECODER_CONTEXTS)}")
        if self.decoder_feedback not in DECODER_FEEDBACKS:
            raise ModelError(f"unknown decoder feedback {self.decoder_feedback!r}; allowed: "
                             f"{', '.join(DECODER_FEEDBACKS)}")
        if self.decoder_context == "word-slot" and self.representation != "phonetic":
            raise ModelError("--decoder-context word-slot needs the phonetic representation "
                             "(it finds the words by the separator symbol)")
        if self.word_order not in WORD_ORDERS:
            raise ModelError(f"unknown word order {self.word_order!r}; allowed: {', '.join(WORD_ORDERS)}")
        if self.word_order != "label" and self.representation != "phonetic":
            raise ModelError(f"--word-order {self.word_order} needs the phonetic representation "
                             "(it finds the words by the separator symbol)")
        if self.decoder_feedback != "none" and self.representation != "phonetic":
            raise ModelError("--decoder-feedback previous needs the phonetic representation "
                             "(it feeds back the symbol produced)")
        if self.input_norm not in INPUT_NORMS:
            raise ModelError(f"unknown input normalisation {self.input_norm!r}; allowed: "
                             f"{', '.join(INPUT_NORMS)}")
        if self.decoder_lead < 0:
            raise ModelError(f"decoder_lead must be >= 0, got {self.decoder_lead}")
        if self.output_dim < 1 or self.output_steps < 1:
            raise ModelError("output_dim and output_steps must be positive")

    @property
    def hears_targets(self) -> bool:
        """Whether the decoder hears the target's symbols in training (its own when it speaks)."""
        return self.decoder_feedback != "none" or self.decoder_context == "word-slot"

    def encoder_sizes(self, modality: str) -> tuple[int, int, int]:
        return (STREAM_DIMS[modality],) + self.encoder_hidden

    def decoder_sizes(self) -> tuple[int, int, int]:
        return (self.output_dim,) + self.decoder_hidden

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ModelError(f"unknown model config key(s): {', '.join(unknown)}")
        data = dict(data)
        data.setdefault("decoder_context", "initial")  # stored before the key existed: the paper's
        return cls(**data)


@dataclass(frozen=True)
class TrainConfig:
    """The protocol's settings for one training run (one model, all its splits)."""

    corpus: str
    teacher: bool = False
    glove: str | None = None
    splits: int = 10
    seed: int = 0
    epochs: int = 5000  # the paper's ceiling; early stopping ends most runs far sooner
    patience: int = 150  # in passes over the scenes (model.protocol.patience_epochs); 50 stopped
    # half the AMTRNN splits on a ~28 % plateau (README, Results)
    batch_size: int = 30
    learning_rate: float = 0.01
    rms_rho: float = 0.9
    rms_eps: float = 1e-7
    fractions: tuple[float, float, float] = (0.75, 0.125, 0.125)
    checkpoint_every: int = 10
    tau_every: int = 1
    holdout: str = "sample"  # model.splits.HOLDOUTS: what the test parts hold out
    restarts: int = 2  # re-initialisations of a split that stalls (model.protocol.stall_line)
    input_noise: float = 0.0  # training-time jitter of the standardised inputs (model.noise)
    context_noise: float = 0.0  # training-time jitter of the cell assembly (model.noise)
    select: str = "accuracy"  # SELECTIONS: what picks a split's kept weights and runs its patience;
    # a stored run without it: "loss"
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fractions", tuple(self.fractions))
        if isinstance(self.model, dict):
            object.__setattr__(self, "model", ModelConfig.from_dict(self.model))
        for name in ("splits", "epochs", "batch_size", "checkpoint_every", "tau_every"):
            if int(getattr(self, name)) < 1:
                raise ModelError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.patience < 1:
            raise ModelError(f"--patience must be at least 1, got {self.patience}")
        check_holdout(self.holdout)
        if self.restarts < 0:
            raise ModelError(f"--restarts must be at least 0, got {self.restarts}")
        if self.select not in SELECTIONS:
            raise ModelError(f"unknown selection {self.select!r}; allowed: {', '.join(SELECTIONS)}")
        for name in ("input_noise", "context_noise"):
            object.__setattr__(self, name, check_sigma(name.replace("_", "-"), getattr(self, name)))
        if self.learning_rate <= 0:
            raise ModelError(f"learning rate must be positive, got {self.learning_rate}")
        if len(self.fractions) != 3 or min(self.fractions) <= 0 or abs(sum(self.fractions) - 1) > 1e-9:
            raise ModelError(f"split fractions must be three positive numbers summing to 1, "
                             f"got {self.fractions}")

    def split_seeds(self) -> list[int]:
        """Split k uses seed ``seed + k`` for both its sub-sampling and its initialisation."""
        return [self.seed + k for k in range(self.splits)]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        data = dict(data)
        data.setdefault("restarts", 0)  # a run stored before restarts existed trains without them
        data.setdefault("select", "loss")  # stored before the key existed: the paper's rule
        data["model"] = ModelConfig.from_dict(data.get("model", {}))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ModelError(f"unknown training config key(s): {', '.join(unknown)}")
        return cls(**data)

    def save(self, path: str | Path) -> None:
        from model.checkpoint import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise ModelError(f"cannot read run config {path}: {exc}") from None
