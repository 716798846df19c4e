"""Command line of the trainer: ``python -m model {train,table1,table2,generalisation,probe,evaluate,diagnose,lexicon,figures,synth}``.

Bad input (missing corpus, unknown modality, a corpus lacking a modality, a malformed GloVe
file, ...) prints one line on stderr and exits with code 2.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from collect.corpus.synthetic import SYNTH_DEFAULTS, make_synthetic_corpus
from collect.packed import CorpusError
from collect.ray_engine import ENGINES, engine_error
from model.config import (
    DECODER_CONTEXTS,
    DECODER_FEEDBACKS,
    DECODER_STARTS,
    SELECTIONS,
    WORD_ORDERS,
    ModelConfig,
    TrainConfig,
    parse_modalities,
)
from model.ctrnn import VARIANTS
from model.draws import draw_dir
from model.errors import ModelError
from model.fused import IMPLEMENTATIONS, PRECISION_CHOICES, resolve_precision
from model.input_norm import INPUT_NORMS
from model.splits import HOLDOUTS, check_holdout

PROG = "nico-model"
TRAIN_DEFAULTS = {"model": ModelConfig.variant, "modalities": ",".join(ModelConfig.modalities),
                  "representation": ModelConfig.representation, "loss": None, "glove": None,
                  "teacher": TrainConfig.teacher, "splits": TrainConfig.splits,
                  "epochs": TrainConfig.epochs, "patience": TrainConfig.patience,
                  "seed": TrainConfig.seed, "checkpoint_every": TrainConfig.checkpoint_every,
                  "input_norm": ModelConfig.input_norm, "decoder_start": ModelConfig.decoder_start,
                  "decoder_context": ModelConfig.decoder_context,
                  "decoder_feedback": ModelConfig.decoder_feedback,
                  "word_order": ModelConfig.word_order,
                  "precision": "auto", "impl": ModelConfig.impl, "holdout": TrainConfig.holdout,
                  "restarts": TrainConfig.restarts, "input_noise": TrainConfig.input_noise,
                  "context_noise": TrainConfig.context_noise, "select": TrainConfig.select}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _holdout(value: str) -> str:
    try:
        check_holdout(value)
    except ModelError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def _protocol_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--corpus", required=True, help="corpus directory holding packed/*.npz")
    p.add_argument("--splits", type=int, default=None,
                   help=f"random sub-samplings (default {TrainConfig.splits})")
    p.add_argument("--epochs", type=int, default=None, help=f"maximum epochs (default "
                   f"{TrainConfig.epochs}, the paper's; early stopping ends most runs sooner)")
    p.add_argument("--patience", type=int, default=None,
                   help="early-stopping patience in passes over the scenes: epochs of the original data; "
                   "a teacher epoch shows each scene 12 times, so there ceil(N/12) epochs "
                   f"(default {TrainConfig.patience})")
    p.add_argument("--seed", type=int, default=None,
                   help=f"split k uses seed+k (default {TrainConfig.seed})")
    p.add_argument("--holdout", type=_holdout, default=None, metavar="{sample,pair,object,variant:V}",
                   help="what the validation and test parts hold out: sample (the paper's: random "
                   "recorded samples, whose twin trial is often in training), pair (whole (action, "
                   "object) pairs, each action and object seen in other pairs), object (whole "
                   "objects, every word of their names seen in other objects' labels) or variant:V "
                   "(test on scene variant V, train on the others: CALVIN's ABC->D) "
                   f"(default {TrainConfig.holdout})")
    p.add_argument("--restarts", type=int, default=None,
                   help="re-initialisations of a split whose patience runs out below the stall line "
                   "(validation accuracy halfway between the verb and verb + colour ceilings), >= 0 "
                   f"(default {TrainConfig.restarts})")
    p.add_argument("--select", choices=SELECTIONS, default=None,
                   help="what early stopping keeps and waits on: loss (the paper's: the lowest "
                   "validation loss) or accuracy (the highest validation phoneme accuracy) "
                   f"(default {TrainConfig.select})")
    p.add_argument("--draws", type=int, default=1,
                   help="train the protocol this many times from other seeds (draw d: seeds "
                   "seed + d * splits ...), in OUT/draw_DD/; results over the draws and over the "
                   "pooled splits, >= 1 (default %(default)s)")
    p.add_argument("--input-noise", type=float, default=None, metavar="SIGMA",
                   help="training-time Gaussian jitter of the standardised inputs, in standard "
                   f"deviations (default {TRAIN_DEFAULTS['input_noise']}: off)")
    p.add_argument("--context-noise", type=float, default=None, metavar="SIGMA",
                   help="training-time Gaussian jitter of the cell assembly (the decoder's initial "
                   f"Csc state) (default {TRAIN_DEFAULTS['context_noise']}: off)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: torch's choice; use 1 on a busy machine)")
    p.add_argument("--input-norm", choices=INPUT_NORMS, default=None,
                   help="standard: every input dimension standardised by its training split's "
                   f"mean and std (default); none: the raw streams (default {ModelConfig.input_norm})")
    p.add_argument("--decoder-start", choices=DECODER_STARTS, default=None,
                   help="lead: y0 = tanh(z0) and one step before the first output; reference: the "
                   "authors' code, y0 = 0, first step = first output; zero-lead: y0 = 0 and two steps "
                   f"before the first output (default {ModelConfig.decoder_start})")
    p.add_argument("--decoder-context", choices=DECODER_CONTEXTS, default=None,
                   help="initial: the cell assembly is the decoder's initial Csc state (the paper's); "
                   "every-step: also heard by every decoder unit at every step; word-slot: word by "
                   "word, each word hearing its slot's own projection, the state started afresh after "
                   "each separator (default: word-slot for the phonetic representation, "
                   "every-step for the word one)")
    p.add_argument("--decoder-feedback", choices=DECODER_FEEDBACKS, default=None,
                   help="none: the decoder has zero input (the paper's); previous: its IO units hear "
                   "the symbol of the step before (the target's in training, its own when it speaks) "
                   f"(default {ModelConfig.decoder_feedback})")
    p.add_argument("--word-order", choices=WORD_ORDERS, default=None,
                   help="label: the decoder says the label's words in order; noun-first: the verb, "
                   "then the object's words last to first (the noun always second), scored in the "
                   f"label's order (phonetic only) (default {ModelConfig.word_order})")
    p.add_argument("--precision", choices=PRECISION_CHOICES, default=None,
                   help="fp32: float32 throughout; bf16: the recurrences' products with bfloat16 "
                   "operands (AMX tiles where the CPU has them), states and sums in float32; auto: "
                   "bf16 where the compiled recurrence has AMX tiles, else fp32; the run records "
                   f"which (default {TRAIN_DEFAULTS['precision']})")
    p.add_argument("--impl", choices=IMPLEMENTATIONS, default=None,
                   help="native: the compiled recurrence (falls back to fused where it cannot be "
                   "built); fused: the same loops in Python; reference: "
                   f"plain autograd (slow) (default {ModelConfig.impl})")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="AMTRNN language-grounding trainer (Heinrich et al. 2020)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    train = sub.add_parser("train", help="train one model on all splits")
    _protocol_options(train)
    train.add_argument("--model", choices=VARIANTS, default=None)
    train.add_argument("--modalities", default=None, help="comma separated subset of au,sm,vi")
    train.add_argument("--representation", choices=("phonetic", "word"), default=None)
    train.add_argument("--loss", choices=("ce", "mse"), default=None,
                       help="ce (softmax cross-entropy, phonetic default) or mse (word default)")
    train.add_argument("--glove", default=None, help="GloVe-format text file (word representation)")
    train.add_argument("--teacher", action="store_true", default=None,
                       help="train on the teacher-extended data (packed/teacher.npz)")
    train.add_argument("--out", default=None, help="run directory (default runs/<model>-...)")
    train.add_argument("--resume", action="store_true", help="continue the run stored in --out")
    train.add_argument("--checkpoint-every", type=int, default=None, help="epochs between checkpoints")
    train.add_argument("--jobs", type=int, default=1,
                       help="draws trained at once, >= 1, each in its own process with --threads "
                       "threads (default %(default)s)")

    for name, text in (("table1", "Table 1: CTRNN / MTRNN / AMTRNN x representation x data"),
                       ("table2", "Table 2: the AMTRNN on every subset of the modalities")):
        table = sub.add_parser(name, help=text)
        _protocol_options(table)
        table.add_argument("--teacher", action="store_true", help="add the teacher-data rows/columns")
        table.add_argument("--out", default=None, help=f"output directory (default runs/{name})")
        table.add_argument("--jobs", type=int, default=1,
                           help="cells trained at once, >= 1, each in its own process with --threads "
                           "threads (default: the cores shared out) (default %(default)s)")
        table.add_argument("--engine", choices=ENGINES, default="local",
                           help="ray: one Ray task per cell declaring --threads CPUs (default 1), on a local "
                           "cluster of --jobs x --threads CPUs or at --ray-address (pip install -e '.[ray]') "
                           "(default %(default)s)")
        table.add_argument("--ray-address", default=None, help="a running Ray cluster (auto or HOST:PORT)")
        if name == "table1":
            table.add_argument("--glove", default=None, help="GloVe file: adds the word columns")

    general = sub.add_parser("generalisation", help="the AMTRNN on au+sm+vi, vi and au+sm under each "
                             "hold-out protocol, over draws")
    _protocol_options(general)
    general.set_defaults(draws=2)
    general.add_argument("--holdouts", default=",".join(HOLDOUTS),
                         help="comma separated hold-out protocols (default %(default)s)")
    general.add_argument("--out", default=None, help="output directory (default runs/generalisation)")
    general.add_argument("--jobs", type=int, default=1, help="runs trained at once, >= 1 (default %(default)s)")
    general.add_argument("--engine", choices=ENGINES, default="local", help="as for the tables")
    general.add_argument("--ray-address", default=None, help="a running Ray cluster (auto or HOST:PORT)")

    probe = sub.add_parser("probe", help="linear probes: what each packed stream carries")
    probe.add_argument("--corpus", required=True, help="corpus directory holding packed/*.npz")
    probe.add_argument("--out", default=None, help="folder for probe.md and probe.csv "
                       "(default runs/probe)")

    evaluate = sub.add_parser("evaluate", help="a finished run's split models on every sample of another "
                              "corpus (sim-to-real: a real EMIL corpus from `collect import-emil`)")
    evaluate.add_argument("run_dir", help="a finished run directory of `model train`")
    evaluate.add_argument("--corpus", required=True, help="the corpus to test on (packed/original.npz)")
    evaluate.add_argument("--out", default=None, help="the evaluation's JSON file "
                          "(default RUNDIR/evaluation-<corpus name>.json)")

    diagnose = sub.add_parser("diagnose", help="where a finished run loses its test rows' action, colour, "
                              "noun and object: probes of inputs, encoders, cell assembly against its words")
    diagnose.add_argument("run_dir", help="a finished run directory of `model train`")
    diagnose.add_argument("--corpus", default=None, help="the run's corpus, if it moved (default: the "
                          "one in its config.json)")
    diagnose.add_argument("--out", default=None, help="the markdown table (default RUNDIR/diagnosis.md; "
                          "the figures per split beside it as diagnosis.json)")

    lexicon = sub.add_parser("lexicon", help="finished runs' test rows read through the training "
                             "vocabulary (each word the known word the decoder scores highest) "
                             "beside the argmax reading; writes RUNDIR/lexicon.json")
    lexicon.add_argument("run_dirs", nargs="+", help="finished phonetic run directories of `model train`")
    lexicon.add_argument("--corpus", default=None, help="the runs' corpus, if it moved (default: the "
                         "one in each config.json)")

    figures = sub.add_parser("figures", help="figures of a finished run")
    figures.add_argument("run_dir")
    figures.add_argument("--split", type=int, default=0, help="split to draw, >= 0 (default %(default)s)")
    figures.add_argument("--sample", type=int, default=None, help="row of the sample figure")
    figures.add_argument("--out", default=None, help="output folder (default RUNDIR/figures)")

    synth = sub.add_parser("synth", help="write a synthetic corpus in the packed format")
    synth.add_argument("--out", required=True, help="corpus folder (new, or one to overwrite the packed sets of)")
    synth.add_argument("--samples", type=int, default=SYNTH_DEFAULTS["n_samples"],
                       help="interactions, >= 1 (default %(default)s)")
    synth.add_argument("--seed", type=int, default=SYNTH_DEFAULTS["seed"], help="default %(default)s")
    synth.add_argument("--max-len", type=int, default=SYNTH_DEFAULTS["max_len"],
                       help="longest perception in steps, >= 2 (default %(default)s)")
    synth.add_argument("--teacher-variants", type=int, default=SYNTH_DEFAULTS["teacher_variants"],
                       help="teacher copies per sample, >= 0 (0: no teacher set) (default %(default)s)")
    return parser


# the options that go into a ModelConfig / TrainConfig field of the same name, for `train`
# and the tables alike (a new option is added here once)
MODEL_FIELDS = ("input_norm", "decoder_start", "decoder_context", "decoder_feedback", "word_order", "impl")
PROTOCOL_FIELDS = ("splits", "seed", "epochs", "patience", "holdout", "restarts", "input_noise",
                   "context_noise", "select")


def _value(args, name: str, stored: dict | None):
    given = getattr(args, name, None)
    if given is not None:
        return given
    if stored is not None and name in stored:
        return stored[name]
    return TRAIN_DEFAULTS[name]


def _precision(args, stored: dict | None) -> str:
    """--precision with "auto" resolved for the run's implementation (a resumed run keeps its own)."""
    return resolve_precision(_value(args, "precision", stored), _value(args, "impl", stored))


def train_config(args: argparse.Namespace) -> tuple[TrainConfig, Path]:
    """The run's TrainConfig from the options; with --resume, unset options keep the stored run's."""
    corpus = str(Path(args.corpus).resolve())
    out = Path(args.out) if args.out else None
    stored = None
    if getattr(args, "resume", False):
        if out is None:
            raise ModelError("--resume needs --out RUNDIR (the run to continue)")
        stored_dir = out if getattr(args, "draws", 1) == 1 else draw_dir(out, 0)
        if not (stored_dir / "config.json").is_file():
            raise ModelError(f"nothing to resume in {stored_dir} (no config.json)")
        old = TrainConfig.load(stored_dir / "config.json")
        stored = dict(old.to_dict(), model=old.model.variant, modalities=",".join(old.model.modalities),
                      representation=old.model.representation, loss=old.model.loss,
                      precision=old.model.precision,
                      **{name: getattr(old.model, name) for name in MODEL_FIELDS})
    representation = _value(args, "representation", stored)
    loss = _value(args, "loss", stored) or ("ce" if representation == "phonetic" else "mse")
    model = ModelConfig(variant=_value(args, "model", stored),
                        modalities=parse_modalities(_value(args, "modalities", stored)),
                        representation=representation, loss=loss, precision=_precision(args, stored),
                        **{name: _value(args, name, stored) for name in MODEL_FIELDS})
    glove = _value(args, "glove", stored)
    config = TrainConfig(corpus=corpus, teacher=bool(_value(args, "teacher", stored)),
                         glove=None if glove is None else str(Path(glove).resolve()),
                         checkpoint_every=_value(args, "checkpoint_every", stored), model=model,
                         **{name: _value(args, name, stored) for name in PROTOCOL_FIELDS})
    if representation == "word" and config.glove is None:
        raise ModelError("the word representation needs --glove PATH, a GloVe-format text file "
                         "(one word and its vector per line); GloVe itself is not shipped here")
    if out is None:
        name = f"{model.variant}-{'+'.join(model.modalities)}-{representation}"
        out = Path("runs") / (name + ("-teacher" if config.teacher else ""))
    return config, out


def _table_config(args: argparse.Namespace) -> TrainConfig:
    glove = getattr(args, "glove", None)
    model = ModelConfig(precision=_precision(args, None), **{name: _value(args, name, None) for name in MODEL_FIELDS})
    return TrainConfig(corpus=str(Path(args.corpus).resolve()), model=model,
                       glove=None if glove is None else str(Path(glove).resolve()),
                       **{name: _value(args, name, None) for name in PROTOCOL_FIELDS})


def _check_corpus(config: TrainConfig, modalities: tuple[str, ...], teacher: bool) -> None:
    from collect.packed import load_packed
    from model.targets import make_coding

    for flag in [False] + ([True] if teacher else []):
        packed = load_packed(config.corpus, teacher=flag)
        packed.require(modalities)
        if config.glove:
            make_coding("word", packed, config.glove)


def _check_out(value: str | None) -> None:
    """--out must be a folder, or a path where one can be made (no file in the way)."""
    if value is None:
        return
    path = Path(value)
    for q in (path, *path.parents):
        if q.exists():
            if not q.is_dir():
                raise ModelError(f"--out {value}: {q} exists and is not a folder")
            return


def run(args: argparse.Namespace) -> int:
    if args.command != "evaluate":  # its --out is a file
        _check_out(getattr(args, "out", None))
    if args.command == "synth":
        for flag, value, least in (("--samples", args.samples, 1), ("--max-len", args.max_len, 2),
                                   ("--teacher-variants", args.teacher_variants, 0)):
            if value < least:
                raise ModelError(f"{flag} must be at least {least}, got {value}")
        path = make_synthetic_corpus(args.out, args.samples, args.seed, max_len=args.max_len,
                                     teacher_variants=args.teacher_variants)
        print(f"wrote synthetic corpus {path} ({args.samples} samples, seed {args.seed})")
        return 0
    if args.command == "probe":
        return _probe(args)
    if args.command == "evaluate":
        from model.transfer import evaluate_run, format_evaluation

        result = evaluate_run(args.run_dir, args.corpus, args.out)
        print(format_evaluation(result))
        print(f"written: {result['path']}")
        return 0
    if args.command == "diagnose":
        return _diagnose(args)
    if args.command == "lexicon":
        return _lexicon(args)
    if args.command == "figures":
        from model.figures import make_figures

        if args.split < 0:
            raise ModelError(f"--split must be at least 0, got {args.split}")
        for path in make_figures(args.run_dir, args.split, args.sample, args.out):
            print(path)
        return 0
    if getattr(args, "threads", None) is not None:
        import torch

        if args.threads < 1:
            raise ModelError(f"--threads must be at least 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    if args.draws < 1:
        raise ModelError(f"--draws must be at least 1, got {args.draws}")
    if args.command == "train" and args.draws > 1:
        return _train_draws(args)
    if args.command == "train":
        from model.protocol import train_run

        config, out = train_config(args)
        from model.ceilings import ceilings_line

        result = train_run(config, out, resume=args.resume, progress=not args.no_progress)
        for metric, (mean, se) in result.summary.items():
            print(f"{metric}: {mean:.3f} ± {se:.3f} % ({len(result.per_split)} splits)")
        print(f"epochs run per split: {' '.join(map(str, result.epochs))} "
              f"(best at {' '.join(map(str, result.best_epochs))}; restarts "
              f"{' '.join(map(str, result.restarts))})")
        if (Path(out) / "lexicon.json").is_file():  # a phonetic run: its lexicon reading
            from model.lexicon import reading_figures

            lexicon = json.loads((Path(out) / "lexicon.json").read_text())
            print("read through the training vocabulary (model lexicon): "
                  + reading_figures(lexicon, "lexicon"))
        print(ceilings_line(result.ceilings))
        print(f"holdout {result.holdout}: test labels seen verbatim in training "
              f"{result.seen_label_percent:.1f} %")
        for k, missing in enumerate(result.unknown):
            if missing:
                print(f"split {k}: held out but never seen in training: {', '.join(missing)}")
        print(f"run directory: {out}")
        return 0
    from model.experiments import run_generalisation, run_table1, run_table2

    if args.jobs < 1:
        raise ModelError(f"--jobs must be at least 1, got {args.jobs}")
    problem = engine_error(args.engine, args.ray_address)  # before anything is built or trained
    if problem:
        raise ModelError(problem)
    base = _table_config(args)
    out = Path(args.out) if args.out else Path("runs") / args.command
    engine = {"engine": args.engine, "ray_address": args.ray_address}
    if args.command == "generalisation":
        holdouts = tuple(h.strip() for h in args.holdouts.split(",") if h.strip())
        for h in holdouts:
            if h not in HOLDOUTS:
                raise ModelError(f"unknown hold-out protocol {h!r} in --holdouts; allowed: {', '.join(HOLDOUTS)}")
        if not holdouts:
            raise ModelError(f"--holdouts names none; allowed: {', '.join(HOLDOUTS)}")
        _check_corpus(base, ("au", "sm", "vi"), False)
        path = run_generalisation(base, out, progress=not args.no_progress, jobs=args.jobs,
                                  threads=args.threads, draws=args.draws, holdouts=holdouts, **engine)
    elif args.command == "table1":
        _check_corpus(base, base.model.modalities, args.teacher)
        path = run_table1(base, out, teacher=args.teacher, progress=not args.no_progress,
                          jobs=args.jobs, threads=args.threads, draws=args.draws, **engine)
    else:
        _check_corpus(dataclasses.replace(base, glove=None), ("au", "sm", "vi"), args.teacher)
        path = run_table2(base, out, teacher=args.teacher, progress=not args.no_progress,
                          jobs=args.jobs, threads=args.threads, draws=args.draws, **engine)
    print(path.read_text(), end="")
    print(f"written: {path} and {path.with_suffix('.csv')}")
    return 0


def _train_draws(args: argparse.Namespace) -> int:
    """``model train --draws N``: the protocol N times from other seeds, then both spreads."""
    from model.ceilings import ceilings_line
    from model.draws import draw_config, seen_label_percent, summary_lines, write_draws
    from model.experiments import run_cells

    config, out = train_config(args)
    if args.jobs < 1:
        raise ModelError(f"--jobs must be at least 1, got {args.jobs}")
    dirs = [draw_dir(out, d) for d in range(args.draws)]
    if not args.resume and any((d / "config.json").exists() for d in dirs):
        raise ModelError(f"{out} already holds draws; pass --resume or choose another --out")
    results = run_cells([(draw_config(config, d), dirs[d]) for d in range(args.draws)],
                        not args.no_progress, args.jobs, args.threads)
    path = write_draws(out, config, results)
    for line in summary_lines(results):
        print(line)
    print(ceilings_line(results[0].ceilings))
    print(f"holdout {config.holdout}: test labels seen verbatim in training "
          f"{seen_label_percent(results):.1f} %")
    print(f"written: {path}")
    return 0


def _probe(args: argparse.Namespace) -> int:
    from collect.packed import load_packed
    from model.checkpoint import atomic_write_text
    from model.probe import probe_corpus, probe_csv, probe_markdown

    packed = load_packed(args.corpus)
    results = probe_corpus(packed)
    out = Path(args.out) if args.out else Path("runs") / "probe"
    title = (f"Linear probes of {Path(args.corpus).name} ({packed.n_pairs} rows): test accuracy % "
             "of each stream, time-pooled (mean, std)")
    text = probe_markdown(results, title)
    atomic_write_text(out / "probe.md", text)
    atomic_write_text(out / "probe.csv", probe_csv(results))
    print(text, end="")
    print(f"written: {out / 'probe.md'} and {out / 'probe.csv'}")
    return 0


def _diagnose(args: argparse.Namespace) -> int:
    from model.checkpoint import atomic_write_text
    from model.diagnose import diagnose_markdown, diagnose_run

    result = diagnose_run(args.run_dir, args.corpus)
    out = Path(args.out) if args.out else Path(args.run_dir) / "diagnosis.md"
    text = diagnose_markdown(result)
    atomic_write_text(out, text)
    atomic_write_text(out.with_suffix(".json"), json.dumps(result, indent=2) + "\n")
    print(text, end="")
    print(f"written: {out} and {out.with_suffix('.json')}")
    return 0


def _lexicon(args: argparse.Namespace) -> int:
    from model.lexicon import lexicon_lines, write_lexicon

    for run_dir in args.run_dirs:
        result = write_lexicon(run_dir, args.corpus)
        print(f"{run_dir}:")
        for line in lexicon_lines(result):
            print(f"  {line}")
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: usage errors (one line, code 2) and --help (0)
        return int(exc.code or 0)
    try:
        return run(args)
    except (ModelError, CorpusError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted (a training run continues with --resume)", file=sys.stderr)
        return 130
