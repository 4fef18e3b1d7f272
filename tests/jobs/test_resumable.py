"""The one resume scheme of label, eval and export (catviz.jobs.resumable): a part is kept
only for the same key and untouched outputs; a damaged marker, a changed output or a part
without a key is done again; and each command's own part round-trips what it keeps."""

from __future__ import annotations

import os
from pathlib import Path

from catviz.jobs.resumable import PARTS_DIR, Part, inputs_key, resume, resuming_line


def test_a_part_is_done_only_for_its_key_and_untouched_outputs(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    part = Part(out, "r", "key-1")
    assert part.done() is None  # nothing finished yet
    target = out / "r.npz"
    target.write_bytes(b"x" * 10)
    part.finish({"frames": 3, "value": float("nan")}, outputs=[target])
    assert part.marker == out / PARTS_DIR / "r.done.json"
    kept = part.done()
    assert kept is not None and kept["frames"] == 3 and kept["value"] != kept["value"]  # NaN
    assert Part(out, "r", "key-2").done() is None  # other inputs
    assert Part(out, "r", None).done() is None  # nothing pins the inputs
    assert Part(out, "other", "key-1").done() is None
    target.write_bytes(b"y" * 11)  # the output was replaced since
    assert part.done() is None
    part.finish({"frames": 3}, outputs=[target])
    st = target.stat()
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns + 1))  # touched, same size
    assert part.done() is None
    part.finish({"frames": 3}, outputs=[target])
    target.unlink()
    assert part.done() is None
    part.marker.write_text('{"format": 1, "key": "key-1", "outp')  # a torn marker
    assert part.done() is None


def test_resume_splits_kept_parts_from_those_to_do(tmp_path: Path) -> None:
    parts = [Part(tmp_path, f"p{i}", f"k{i}") for i in range(3)]
    parts[1].finish({"i": 1})
    Part(tmp_path, "p2", "stale").finish({"i": 2})
    kept, todo = resume([*parts, None])
    assert kept == {1: {"i": 1}} and todo == [0, 2, 3]
    line = resuming_line(len(kept), 4, "evaluated", tmp_path)
    assert line == f"resuming: 1 of 4 recordings already evaluated (kept in {tmp_path}/.parts)"


def test_the_key_follows_every_input(tmp_path: Path) -> None:
    ckpt, rec = tmp_path / "ckpt", tmp_path / "r.bag"
    ckpt.mkdir()
    (ckpt / "model.safetensors").write_bytes(b"w1")
    rec.write_bytes(b"x" * 10)
    key = inputs_key(read=[ckpt], stamped=[rec], options={"every": 1})
    assert inputs_key(read=[ckpt], stamped=[rec], options={"every": 1}) == key
    assert inputs_key(read=[ckpt], stamped=[rec], options={"every": 2}) != key
    (ckpt / "model.safetensors").write_bytes(b"w2")
    assert inputs_key(read=[ckpt], stamped=[rec], options={"every": 1}) != key


def test_an_export_part_keeps_its_summary(tmp_path: Path) -> None:
    from catviz.core.assets import CATWORLD_CHECKPOINT
    from catviz.export.npz import ExportJob, ExportSummary, export_job, with_part
    from catviz.profiles import load_profiles

    rec, target = tmp_path / "r.bag", tmp_path / "out" / "r.npz"
    rec.write_bytes(b"x" * 10)
    target.parent.mkdir()
    target.write_bytes(b"PK an export")
    job = ExportJob(
        CATWORLD_CHECKPOINT, "fp32", None, 1, rec, (load_profiles()["wheeled"],), target,
        None, 1, None, None,
    )  # fmt: skip
    job = with_part(job, target.parent)
    assert job.part is not None and job.part.name == "r"
    summary = ExportSummary("r", target, frames=3, profiles=("wheeled",))
    job.part.finish(summary.to_dict(), outputs=[target])
    kept = export_job(job)  # kept: neither the checkpoint nor the recording is opened
    assert kept.frames == 3 and kept.path == target and kept.notes[-1].startswith("kept:")
    assert with_part(job, target.parent).part == job.part  # the same inputs, the same key


def test_a_label_part_is_keyed_by_the_recording_and_every_option(tmp_path: Path) -> None:
    from dataclasses import replace

    from catviz.config import ReplayConfig
    from catviz.labels.health import default_thresholds
    from catviz.labels.run import LabelJob, label_part
    from catviz.labels.seeds import SeedParams
    from catviz.profiles import get_profile

    rec = tmp_path / "r.bag"
    rec.write_bytes(b"x" * 10)
    job = LabelJob(
        rec, tmp_path / "labels", "classic", None, None, ReplayConfig(), get_profile("wheeled"),
        default_thresholds("classic"), SeedParams(), None, None, 1, False,
    )  # fmt: skip
    part = label_part(job, tmp_path / "labels", "r").part
    assert part is not None and part == label_part(job, tmp_path / "labels", "r").part
    for other in (replace(job, every=2), replace(job, seed_params=SeedParams(bg_height_m=2.0))):
        again = label_part(other, tmp_path / "labels", "r").part
        assert again is not None and again.key != part.key
    rec.write_bytes(b"y" * 11)  # the recording changed
    again = label_part(job, tmp_path / "labels", "r").part
    assert again is not None and again.key != part.key


def test_a_finished_label_folder_is_kept_until_it_changes(tmp_path: Path) -> None:
    from catviz.config import ReplayConfig
    from catviz.labels.health import default_thresholds
    from catviz.labels.run import LabelJob, label_job, label_part
    from catviz.labels.seeds import SeedParams
    from catviz.labels.storage import INDEX
    from catviz.profiles import get_profile
    from tests._flatworld import write_flat_bag

    rec, out = tmp_path / "r_wheeled", tmp_path / "labels"
    write_flat_bag(rec, "mcap", n_frames=6)
    job = LabelJob(
        rec, out, "classic", None, None, ReplayConfig(), get_profile("wheeled"),
        default_thresholds("classic"), SeedParams(), None, None, 1, False,
    )  # fmt: skip
    job = label_part(job, out, "r_wheeled")
    first = label_job(job)
    assert first.frames == 6 and first.computed == 6 and first.seconds > 0
    assert (out / PARTS_DIR / "r_wheeled.done.json").is_file()
    kept = label_job(job)  # the marker: nothing read, the folder as it is
    assert (kept.frames, kept.computed, kept.resumed, kept.seconds) == (6, 0, 6, 0.0)
    assert (kept.flagged, kept.unlabelled) == (first.flagged, first.unlabelled)
    index = out / INDEX
    st = index.stat()
    os.utime(index, ns=(st.st_atime_ns, st.st_mtime_ns + 1))  # as a review import would
    again = label_job(job)  # gone over again: every frame resumed from the folder
    assert (again.frames, again.computed, again.resumed) == (6, 0, 6) and again.seconds > 0
    assert label_job(job).seconds == 0.0  # and kept once more
