"""The command line: a tiny end-to-end run, resume, figures, and one-line errors (exit 2)."""
from __future__ import annotations

import json

import pytest
import torch

from collect.corpus.synthetic import make_synthetic_corpus
from model.cli import main

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_synthetic_corpus(tmp_path_factory.mktemp("corpus"), 16, seed=2, max_len=20,
                                 teacher_variants=1)


def error_of(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_train_resume_and_figures(corpus, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["train", "--corpus", str(corpus), "--splits", "2", "--patience", "5",
            "--out", str(run), "--no-progress", "--model", "mtrnn", "--modalities", "sm,vi",
            "--impl", "fused"]
    assert main(base + ["--epochs", "2"]) == 0
    out = capsys.readouterr().out
    lexicon = json.loads((run / "lexicon.json").read_text())["summary_percent"]["lexicon"]
    assert "symbol_accuracy:" in out
    assert (f"read through the training vocabulary (model lexicon): phonemes "
            f"{lexicon['symbol_accuracy'][0]:.1f}") in out
    assert main(["train", "--corpus", str(corpus), "--out", str(run), "--resume",
                 "--epochs", "3", "--no-progress"]) == 0
    stored = json.loads((run / "config.json").read_text())
    assert stored["epochs"] == 3 and stored["model"]["modalities"] == ["sm", "vi"]
    assert stored["model"]["impl"] == "fused"  # the resumed run keeps the stored implementation
    assert json.loads((run / "results.json").read_text())["epochs"] == [3, 3]
    capsys.readouterr()
    assert main(["figures", str(run), "--sample", "3"]) == 0
    paths = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[1] for p in paths) == [
        "cell_assemblies.png", "sample_3.png", "timescales.png"]
    for p in paths:
        assert open(p, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_precision_auto_records_what_the_run_used(corpus, tmp_path, capsys):
    # the default: bf16 where the compiled recurrence has AMX tiles, else fp32; config.json holds
    # the resolved value, so a resumed run (or another machine reading it) trains the same way
    from model import fused
    compiled = fused.native.load() if fused.native_available() else None
    expected = "bf16" if compiled is not None and compiled.has_amx() else "fp32"
    run = tmp_path / "run"
    assert main(["train", "--corpus", str(corpus), "--splits", "1", "--epochs", "1", "--out", str(run),
                 "--no-progress", "--model", "ctrnn", "--modalities", "sm"]) == 0
    assert json.loads((run / "config.json").read_text())["model"]["precision"] == expected
    assert fused.resolve_precision("auto", "fused") == "fp32" and fused.resolve_precision("fp32") == "fp32"
    with pytest.raises(ValueError, match="unknown precision 'fp16'; allowed: auto, fp32, bf16"):
        fused.resolve_precision("fp16")


def test_synth_writes_a_corpus(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "c"), "--samples", "5", "--max-len", "12"]) == 0
    assert (tmp_path / "c" / "packed" / "original.npz").is_file()
    assert (tmp_path / "c" / "packed" / "teacher.npz").is_file()


def test_teacher_table_prints_both_data_sets_ceilings(corpus, tmp_path, capsys):
    out = tmp_path / "t1"
    assert main(["table1", "--corpus", str(corpus), "--splits", "1", "--epochs", "1", "--teacher",
                 "--out", str(out), "--no-progress"]) == 0
    text = (out / "table1.md").read_text()
    assert "| teacher_phonetic_amtrnn |" in text
    original, teacher = [line for line in text.splitlines() if "label ceilings" in line]
    assert teacher.startswith("teacher data: label ceilings") and original.startswith("label ceilings")
    assert "hold-out protocol sample: test labels seen verbatim in training" in text


def test_table_over_draws_under_a_holdout(corpus, tmp_path):
    out = tmp_path / "t1"
    assert main(["table1", "--corpus", str(corpus), "--splits", "1", "--epochs", "1", "--draws", "2",
                 "--holdout", "object", "--out", str(out), "--no-progress"]) == 0
    text = (out / "table1.md").read_text()
    assert "hold-out protocol object: test labels seen verbatim in training 0.0 %" in text
    assert "each cell over 2 draws" in text
    for variant in ("ctrnn", "mtrnn", "amtrnn"):
        for d in range(2):
            assert (out / f"original_phonetic_{variant}" / f"draw_{d:02d}" / "results.json").is_file()
    rows = (out / "table1.csv").read_text().splitlines()[1:]
    assert len(rows) == 3 and all(row.split(",")[5] == "2" for row in rows)  # n = draws


def test_table_command_writes_markdown_and_csv(corpus, tmp_path, capsys):
    out = tmp_path / "t2"
    # one split of one epoch per cell keeps this quick; the format is what is checked
    assert main(["table2", "--corpus", str(corpus), "--splits", "1", "--epochs", "1",
                 "--out", str(out), "--no-progress"]) == 0
    text = (out / "table2.md").read_text()
    assert "| Sensory input | au + sm + vi |" in text and " ± n/a" in text
    assert len((out / "table2.csv").read_text().splitlines()) == 1 + 7
    # the same cells trained in 2 worker processes give the same table
    parallel = tmp_path / "t2_jobs"
    assert main(["table2", "--corpus", str(corpus), "--splits", "1", "--epochs", "1",
                 "--out", str(parallel), "--no-progress", "--jobs", "2", "--threads", "1"]) == 0
    assert (parallel / "table2.csv").read_text() == (out / "table2.csv").read_text()
    # a cell failing in a worker (stored with other options) is one clear error, exit 2
    assert "options differ" in error_of(
        capsys, ["table2", "--corpus", str(corpus), "--splits", "2", "--epochs", "1",
                 "--out", str(parallel), "--no-progress", "--jobs", "2", "--threads", "1"])
    assert "--jobs must be at least 1, got 0" in error_of(
        capsys, ["table1", "--corpus", str(corpus), "--out", str(tmp_path / "t1"), "--jobs", "0"])


def test_bad_input_gives_one_line_and_exit_2(corpus, tmp_path, capsys):
    assert "corpus directory not found" in error_of(
        capsys, ["train", "--corpus", str(tmp_path / "none"), "--out", str(tmp_path / "r")])
    assert "unknown modality 'ir'" in error_of(
        capsys, ["train", "--corpus", str(corpus), "--modalities", "au,ir"])
    partial = make_synthetic_corpus(tmp_path / "partial", 6, seed=1, max_len=10,
                                    teacher_variants=0, modalities=("au", "sm"))
    assert "no 'vi' stream" in error_of(
        capsys, ["train", "--corpus", str(partial), "--out", str(tmp_path / "r2")])
    glove = tmp_path / "bad.txt"
    glove.write_text("push 1 2\nball 1\n")
    assert "malformed GloVe file" in error_of(
        capsys, ["train", "--corpus", str(corpus), "--representation", "word",
                 "--glove", str(glove), "--out", str(tmp_path / "r3")])
    assert "needs --glove PATH" in error_of(
        capsys, ["train", "--corpus", str(corpus), "--representation", "word"])
    assert "nothing to resume" in error_of(
        capsys, ["train", "--corpus", str(corpus), "--resume", "--out", str(tmp_path / "r4")])
    assert "invalid choice" in error_of(capsys, ["train", "--corpus", str(corpus), "--model", "gru"])
    assert not (tmp_path / "r").exists() and not (tmp_path / "r3").exists()


@pytest.mark.parametrize("argv, message", [
    (["train", "--out", "FILE"], "exists and is not a folder"),
    (["table2", "--out", "FILE/sub"], "exists and is not a folder"),
    (["probe", "--out", "FILE"], "exists and is not a folder"),
    (["train", "--splits", "0"], "--splits must be at least 1, got 0"),
    (["train", "--epochs", "-1"], "--epochs must be at least 1"),
    (["train", "--patience", "0"], "--patience must be at least 1"),
    (["train", "--checkpoint-every", "0"], "--checkpoint-every must be at least 1"),
    (["train", "--threads", "0"], "--threads must be at least 1"),
    (["train", "--splits", "x"], "invalid int value: 'x'"),
    (["table1", "--splits", "0"], "--splits must be at least 1, got 0"),
    (["table2", "--epochs", "0"], "--epochs must be at least 1, got 0"),
    (["table2", "--jobs", "0"], "--jobs must be at least 1, got 0"),
    (["table1", "--input-norm", "minmax"], "invalid choice: 'minmax'"),
    (["table2", "--ray-address", "auto"], "--ray-address needs --engine ray"),
    (["train", "--impl", "fused", "--precision", "bf16"], "--precision bf16 needs the compiled recurrence"),
    (["table1", "--precision", "fp16"], "invalid choice: 'fp16'"),
])
def test_every_bad_number_choice_or_folder_exits_2(corpus, tmp_path, capsys, argv, message):
    out = tmp_path / "run"
    (tmp_path / "FILE").write_text("x")
    argv = [a.replace("FILE", str(tmp_path / "FILE")) for a in argv]
    err = error_of(capsys, [argv[0], "--corpus", str(corpus), "--out", str(out), *argv[1:]])
    assert message in err and not out.exists()


def test_bad_synth_and_figures_input_exits_2(tmp_path, capsys):
    assert "--samples must be at least 1, got 0" in error_of(capsys, ["synth", "--out", str(tmp_path / "a"), "--samples", "0"])
    assert "--teacher-variants must be at least 0" in error_of(
        capsys, ["synth", "--out", str(tmp_path / "b"), "--teacher-variants", "-1"])
    assert "--max-len must be at least 2, got 1" in error_of(capsys, ["synth", "--out", str(tmp_path / "c"), "--max-len", "1"])
    (tmp_path / "file").write_text("x")
    assert "exists and is not a folder" in error_of(capsys, ["synth", "--out", str(tmp_path / "file")])
    assert "exists and is not a folder" in error_of(capsys, ["synth", "--out", str(tmp_path / "file" / "x")])
    assert "--split must be at least 0" in error_of(capsys, ["figures", str(tmp_path), "--split", "-1"])
    assert "holds no finished run" in error_of(capsys, ["figures", str(tmp_path)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_word_representation_trains_with_a_glove_file(corpus, tmp_path, capsys):
    from collect.packed import load_packed

    vocabulary = [str(w) for w in load_packed(corpus).vocabulary]
    rng = torch.Generator().manual_seed(0)
    lines = [f"{w} " + " ".join(f"{v:.4f}" for v in torch.randn(6, generator=rng).tolist())
             for w in vocabulary + ["unused"]]
    (tmp_path / "glove.txt").write_text("\n".join(lines) + "\n")
    run = tmp_path / "word"
    assert main(["train", "--corpus", str(corpus), "--representation", "word", "--glove",
                 str(tmp_path / "glove.txt"), "--splits", "1", "--epochs", "2", "--out", str(run),
                 "--no-progress"]) == 0
    coding = json.loads((run / "coding.json").read_text())
    assert coding["representation"] == "word" and len(coding["vectors"][0]) == 6
    model = json.loads((run / "config.json").read_text())["model"]
    assert model["loss"] == "mse"
    assert model["decoder_context"] == "every-step"  # word slots need the phonetic representation
