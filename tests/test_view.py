"""`python -m collect view`: a sample's Rerun recording, read back with Rerun's own reader
(rerun.chunk.RrdReader): entity paths, row counts, time ranges and values against the files."""
from __future__ import annotations

import sys
from collections import defaultdict

import cv2
import numpy as np
import pytest
import rerun as rr

from collect import layout
from collect.cli import main
from collect.layout import TEACHER_VIDEO
from collect.sample import motor_columns, sample_manifest, sim_clock, synced_csv, video_file, wav_file
from collect.sample.boxes_file import read_boxes


def read_rrd(path) -> tuple[str, dict[str, list]]:
    """(recording id, entity path -> its chunks' record batches, static ones under '<path>:static')."""
    reader = rr.chunk.RrdReader(path)
    [store] = reader.recordings()
    out = defaultdict(list)
    for chunk in reader.stream(store=store).collect().stream().to_chunks():
        out[chunk.entity_path + (":static" if chunk.is_static else "")].append(chunk.to_record_batch())
    return store.recording_id, out


def column(batches: list, name: str) -> list:
    """One column over an entity's chunks, in time order."""
    rows = [(t, v) for b in batches for t, v in zip(b.column("time").to_pylist(), b.column(name).to_pylist())]
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def times(batches: list, timeline: str = "time") -> np.ndarray:
    return np.sort(np.concatenate([b.column(timeline).to_numpy() for b in batches]))


def stamp(isotime: str) -> np.datetime64:
    return np.datetime64(sim_clock.parse_isotime(isotime), "ns")


@pytest.fixture(scope="module")
def recorded(tiny_corpus, tmp_path_factory):
    sample = layout.list_sample_dirs(tiny_corpus)[0]
    rrd = tmp_path_factory.mktemp("rrd") / "sample.rrd"
    assert main(["view", str(sample), "--out", str(rrd)]) == 0
    return sample, rrd, *read_rrd(rrd)


def test_recording_has_every_stream(recorded):
    sample, rrd, recording_id, ent = recorded
    assert (sample / TEACHER_VIDEO).is_file()
    motors = {f"/motors/{kind}/{m}" for kind in ("position", "current") for m in motor_columns.MOTORS}
    timed = {"/cameras/left", "/cameras/right", "/cameras/right/object_box", "/cameras/teacher",
             "/touch/x", "/touch/y", "/touch/z", "/touch/count", "/audio/wav", "/audio/waveform/left",
             "/audio/waveform/right", "/audio/spectrogram"} | motors
    static = {"/sample/label", "/sample/outcome", "/sample/phases", "/audio/waveform/left", "/audio/waveform/right"}
    assert {e for e in ent if not e.endswith(":static")} == timed
    assert {e[:-len(":static")] for e in ent if e.endswith(":static")} - {"/__properties"} == static
    manifest = sample_manifest.read_manifest(sample)
    assert recording_id == f"{manifest['action']}/{manifest['sample_number']}"


def test_frames_motors_and_touch_follow_the_csv(recorded):
    sample, _, _, ent = recorded
    data = synced_csv.read_synced_csv(sample / layout.synced_csv_name("right"))
    clock = np.array([stamp(s) for s in data.isotime])
    for cam in ("left", "right"):
        assert sum(b.num_rows for b in ent[f"/cameras/{cam}"]) == video_file.count_video_frames(sample / layout.video_name(cam))
    assert sum(b.num_rows for b in ent["/cameras/teacher"]) == video_file.count_video_frames(sample / TEACHER_VIDEO)
    assert np.array_equal(times(ent["/cameras/right"]), clock)
    assert np.array_equal(times(ent["/cameras/right"], "frame"), np.arange(data.n_rows))
    for i, motor in enumerate(motor_columns.MOTORS):
        assert np.array_equal(times(ent[f"/motors/position/{motor}"]), clock)
        assert np.array_equal(np.concatenate(column(ent[f"/motors/position/{motor}"], "Scalars:scalars")),
                              data.positions[:, i])
        assert np.array_equal(np.concatenate(column(ent[f"/motors/current/{motor}"], "Scalars:scalars")),
                              data.currents[:, i])
    for i, axis in enumerate("xyz"):
        assert np.array_equal(np.concatenate(column(ent[f"/touch/{axis}"], "Scalars:scalars")), data.touch_xyz[:, i])
    # the first right-eye image is the video's first frame (JPEG-encoded)
    jpeg = column(ent["/cameras/right"], "EncodedImage:blob")[0][0]
    image = cv2.cvtColor(cv2.imdecode(np.frombuffer(bytes(jpeg), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    frame = video_file.read_video(sample / layout.video_name("right"), max_frames=1)[0]
    assert image.shape == frame.shape and np.abs(image.astype(int) - frame).mean() < 4


def test_boxes_are_the_ground_truth(recorded):
    sample, _, _, ent = recorded
    boxes = read_boxes(sample)
    visible = (boxes[:, 4] > 0) & (boxes[:, 7] == 0)
    assert visible.sum() > 0
    centers = column(ent["/cameras/right/object_box"], "Boxes2D:centers")
    assert len(centers) == len(boxes) and [len(c) > 0 for c in centers] == list(visible)
    got = np.array([c[0] for c in centers if c])
    assert np.allclose(got, (boxes[visible, 0:2] + boxes[visible, 2:4]) / 2)


def test_audio_is_on_the_wav_clock(recorded):
    sample, _, _, ent = recorded
    wav = wav_file.find_wav(sample)
    info = wav_file.wav_info(wav)
    start = stamp(wav_file.wav_start_isotime(wav))
    end = start + np.timedelta64(int(info.duration_s * 1e9), "ns")
    assert list(times(ent["/audio/wav"])) == [start]
    assert bytes(column(ent["/audio/wav"], "AssetAudio:blob")[0][0]) == wav.read_bytes()
    first_frame = stamp(synced_csv.read_synced_csv(sample / layout.synced_csv_name("right")).isotime[0])
    assert start < first_frame  # the audio starts before the video, as in EMIL
    for ch in ("left", "right"):
        t = times(ent[f"/audio/waveform/{ch}"])
        assert t[0] == start and end - np.timedelta64(2, "ms") <= t[-1] <= end
        assert all(len(v) == 2 and v[0] <= v[1] for v in column(ent[f"/audio/waveform/{ch}"], "Scalars:scalars"))
    spec = times(ent["/audio/spectrogram"])
    assert start < spec[0] and spec[-1] <= end and len(spec) >= int(info.duration_s / 0.1) - 1


def test_label_and_episode_text(recorded):
    sample, _, _, ent = recorded
    manifest = sample_manifest.read_manifest(sample)
    text = {e: column_static(ent[f"/sample/{e}:static"]) for e in ("label", "outcome", "phases")}
    assert manifest["label"] in text["label"] and " ".join(manifest["phonemes"]) in text["label"]
    assert str(manifest["outcome"]["success"]).lower() in text["outcome"]
    assert all(p in text["phases"] for p in manifest["phases"])


def column_static(batches: list) -> str:
    return batches[0].column("TextDocument:text").to_pylist()[0][0]


def test_default_file_name_in_the_current_folder(tiny_corpus, tmp_path, monkeypatch, capsys):
    sample = layout.list_sample_dirs(tiny_corpus)[-1]
    monkeypatch.chdir(tmp_path)
    assert main(["view", str(sample)]) == 0
    manifest = sample_manifest.read_manifest(sample)
    name = f"{manifest['action']}_{manifest['sample_number']}.rrd"
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]
    assert name in capsys.readouterr().out
    assert read_rrd(tmp_path / name)[0] == f"{manifest['action']}/{manifest['sample_number']}"


def test_bad_input_is_one_error_line(tiny_corpus, tmp_path, cli_error, monkeypatch):
    sample = str(layout.list_sample_dirs(tiny_corpus)[0])
    out = tmp_path / "x.rrd"
    assert "does not exist" in cli_error(["view", str(tmp_path / "nope"), "--out", str(out)])
    assert "not a sample folder" in cli_error(["view", str(tiny_corpus), "--out", str(out)])
    assert "not a sample folder" in cli_error(["view", str(tmp_path), "--out", str(out)])
    assert "is a folder" in cli_error(["view", sample, "--out", str(tmp_path)])
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "display" in cli_error(["view", sample, "--spawn"])
    monkeypatch.setitem(sys.modules, "rerun", None)  # as if rerun-sdk were not installed
    assert "pip install -e '.[viz]'" in cli_error(["view", sample, "--out", str(out)])
    assert list(tmp_path.iterdir()) == []
