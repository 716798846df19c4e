"""The corpus plan (numbering, seeds, settings) and the bad-input checks of `collect run`
(one line on stderr, exit code 2, nothing started)."""
from __future__ import annotations

import json

import pytest

from collect.cli import main
from collect.plan.corpus_plan import CorpusPlan, make_plan, sample_number, sample_seed
from nico_sim.actions import ACTIONS
from nico_sim.objects import object_names


def test_default_plan_is_emil_v1_size(tmp_path):
    plan = make_plan(tmp_path / "c")
    jobs = plan.jobs()
    assert len(jobs) == 240 and len(plan.objects) == 30 and plan.actions == tuple(ACTIONS)
    assert plan.teacher_data and plan.teacher_camera and plan.features
    numbers = [j.sample_number for j in jobs]
    assert numbers == sorted(numbers) and len(set(numbers)) == 240
    assert len({j.seed for j in jobs}) == 240


def test_sample_numbers_do_not_depend_on_the_selection(tmp_path):
    full = {(j.object_name, j.action, j.trial): j for j in make_plan(tmp_path / "a", trials=3).jobs()}
    part = make_plan(tmp_path / "b", objects="yellow seal,red car", actions="lift", trials=2).jobs()
    assert len(part) == 4
    for j in part:
        assert full[(j.object_name, j.action, j.trial)] == j
    names, acts = object_names(), tuple(ACTIONS)
    assert sample_number(names[1], acts[2], 2, names, acts) == 120 + 4 + 2


def test_seeds_depend_on_the_corpus_seed_and_the_address():
    assert sample_seed(0, "red car", "push", 1) == sample_seed(0, "red car", "push", 1)
    assert len({sample_seed(s, o, a, t) for s in (0, 1) for o in ("red car", "blue car")
                for a in ("push", "lift") for t in (1, 2)}) == 16


def run_cli(capsys, *args):
    try:
        code = main(["run", *args])
    except SystemExit as exc:  # argparse's own errors: an unknown flag, a bad choice or number
        code = exc.code
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize("args, message", [
    (["--objects", "purple car"], "unknown object 'purple car'"),
    (["--actions", "push,throw"], "unknown action 'throw'"),
    (["--trials", "0"], "--trials 0"),
    (["--resolution", "64by48"], "expected WIDTHxHEIGHT"),
    (["--resolution", "65x48"], "width 65 must be an even integer"),
    (["--resolution", "64x47"], "height 47 must be an even integer"),
    (["--workers", "0"], "--workers 0"),
    (["--vgg-weights", "/nonexistent/vgg16.pth"], "no such file"),
    (["--vgg-size", "16"], "--vgg-size 16"),
    (["--renderer", "vulkan"], "--renderer 'vulkan'"),
    (["--vgg-weights", "MALFORMED"], "cannot load"),
    (["--vgg-view", "side"], "invalid choice: 'side'"),
    (["--vgg-precision", "fp16"], "invalid choice: 'fp16'"),
    (["--packed-sm", "sm_smooth4"], "--packed-sm 'sm_smooth4'"),
    (["--preset", "huge"], "invalid choice: 'huge'"),
    (["--trials", "two"], "invalid int value: 'two'"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, message):
    if "MALFORMED" in args:  # a file that exists but is no state dict: refused before any work
        (tmp_path / "bad.pth").write_bytes(b"these are not VGG16 weights")
        args = [str(tmp_path / "bad.pth") if a == "MALFORMED" else a for a in args]
    out = tmp_path / "c"
    code, err = run_cli(capsys, "--out", str(out), *args)
    assert code == 2
    assert err.startswith("error: ") and message in err and len(err.splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_folder_that_is_not_a_corpus_is_refused(tmp_path, capsys):
    out = tmp_path / "photos"
    out.mkdir()
    (out / "holiday.jpg").write_bytes(b"x")
    code, err = run_cli(capsys, "--out", str(out))
    assert code == 2 and "holds files but no corpus" in err
    assert sorted(p.name for p in out.iterdir()) == ["holiday.jpg"]


def test_unwritable_folder_is_refused(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, err = run_cli(capsys, "--out", str(blocker / "corpus"))
    assert code == 2 and "not writable" in err


def test_resuming_with_other_settings_is_refused(tmp_path, capsys):
    out = tmp_path / "c"
    plan = make_plan(out, resolution="64x48")
    (out / ".collect").mkdir(parents=True)
    (out / ".collect" / "settings.json").write_text(json.dumps(plan.settings_record()))
    code, err = run_cli(capsys, "--out", str(out), "--resolution", "96x72")
    assert code == 2 and "width=64" in err


def test_unknown_option_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--out", "x", "--colour", "red"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.startswith("error: ")


@pytest.mark.parametrize("command", ["verify", "info", "features"])
def test_a_folder_that_is_no_corpus_is_bad_input_for_every_reader(tmp_path, cli_error, command):
    assert "does not exist" in cli_error([command, str(tmp_path / "none")])
    assert "is empty" in cli_error([command, str(tmp_path)])
    (tmp_path / "notes.txt").write_text("x")
    assert "holds no corpus" in cli_error([command, str(tmp_path)])
    assert "is not a folder" in cli_error([command, str(tmp_path / "notes.txt")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # nothing written


def test_cli_defaults_are_the_plans(tmp_path):
    from collect.cli import build_parser
    from collect.plan.corpus_plan import CorpusPlan, make_plan

    args = build_parser().parse_args(["run", "--out", str(tmp_path / "c")])
    for name in ("seed", "renderer", "vgg_weights", "vgg_view", "vgg_precision", "packed_sm", "features"):
        assert getattr(args, name) == getattr(CorpusPlan, name), name
    plan = make_plan(tmp_path / "c", workers=1)
    assert (plan.trials, plan.width, plan.height, plan.vgg_size) == \
        (CorpusPlan.trials, CorpusPlan.width, CorpusPlan.height, CorpusPlan.vgg_size)
    # the default corpus must not depend on the CPU: fp32, never resolved from the CPU's ISA
    assert CorpusPlan.vgg_precision == "fp32" and plan.vgg_precision == "fp32"


def test_verify_and_info_of_a_missing_corpus_exit_2(tmp_path, capsys):
    assert main(["verify", str(tmp_path / "none")]) == 2
    assert main(["info", str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err.count("error: ") == 2


def test_plan_is_a_value():
    a = CorpusPlan(out=__import__("pathlib").Path("x"), objects=("red car",), actions=("push",))
    assert a.settings_record()["objects"] == ["red car"] and "workers" not in a.settings_record()


def test_unpronounceable_catalog_word_stops_the_run_before_work(tmp_path, capsys, monkeypatch):
    import collect.language as language
    import collect.plan.corpus_plan as corpus_plan

    def fake_check(names, actions):
        raise language.VocabularyError("words missing from the pronunciation dictionary: 'zorbly'")

    monkeypatch.setattr(corpus_plan, "check_catalog", fake_check)  # where the plan calls it
    code, err = run_cli(capsys, "--out", str(tmp_path / "c"))
    assert code == 2 and "zorbly" in err and not (tmp_path / "c").exists()
