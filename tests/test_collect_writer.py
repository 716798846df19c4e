"""The sample writer on a synthetic in-memory recording (no simulation): every EMIL file,
PNG frames, boxes, features aligned, the sample passes verify; and the run summary."""
from __future__ import annotations

import json

from fakes import fake_recording

from collect import layout
from collect.layout import BOXES_FILE, TEACHER_VIDEO
from collect.plan.corpus_plan import make_plan
from collect.plan.runner import Summary
from collect.sample import features_file, sim_clock, synced_csv, video_file, wav_file
from collect.sample.checks import verify_sample
from collect.sample.writer import write_recording


def test_written_sample_is_complete_and_passes_verify(tmp_path):
    plan = make_plan(tmp_path / "c", objects="red car", actions="push", trials=1, resolution="32x24",
                     png_frames=True)
    job = plan.jobs()[0]
    rec = fake_recording()
    d = write_recording(plan.out, job, rec, plan.sample_settings())
    assert d == layout.sample_dir(plan.out, "push", job.sample_number)
    assert verify_sample(d) == []
    assert len(list((d / "camera1").glob("picture-*.png"))) == 120
    assert (d / "camera2" / "picture-120.png").is_file() and (d / TEACHER_VIDEO).is_file()
    boxes = (d / BOXES_FILE).read_text().splitlines()
    assert boxes[0] == "frame,x0,y0,x1,y1,visible_pixels,occluded,truncated,out_of_view" and len(boxes) == 121
    data = synced_csv.read_synced_csv(d / layout.synced_csv_name("left"))
    assert sim_clock.seconds_between(wav_file.wav_start_isotime(wav_file.find_wav(d)), data.isotime[0]) == 0.5
    assert data.touch_isotime[0] == "" and data.touch_isotime[-1] != ""
    meta = json.loads((d / "meta.json").read_text())
    assert meta["label"] == "push red car" and meta["object"]["category"] == "car"
    assert meta["trial"] == 1 and meta["seed"] == job.seed and meta["outcome"]["success"] is False
    feats = features_file.read_features(d)
    assert all(v.shape[0] == 120 for v in feats.values())
    # table videos have each eye's crop size
    assert video_file.read_video(d / layout.video_name("right", "table"), 1).shape[1:3] == (14, 18)


def test_writing_the_same_sample_twice_gives_identical_bytes(tmp_path):
    files = []
    for name in ("a", "b"):
        plan = make_plan(tmp_path / name, objects="red car", actions="push", trials=1, resolution="32x24")
        d = write_recording(plan.out, plan.jobs()[0], fake_recording(), plan.sample_settings())
        files.append({p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()})
    assert files[0] == files[1]


def test_summary_reports_failures_and_unachieved_actions():
    s = Summary(planned=3, already_present=1, recorded=1, failures=[("lift/2", "RuntimeError: boom")],
                not_achieved=[("push/0", "missed: the object did not move")], high_current=[("push/0", 1200.0)],
                wall_s=30.0, sample_wall_s=20.0)
    text = "\n".join(s.lines())
    assert "1 failed" in text and "FAILED lift/2: RuntimeError: boom" in text
    assert "action not achieved in 1 sample(s)" in text and "push/0: missed" in text
    assert "current above 1000 mA" in text and "3.00 samples/min" in text
