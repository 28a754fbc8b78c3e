"""The shipped reference log opens with rosbags and replays to the same decisions.

The expected figures are read from the log itself (its steps, its triggered steps, its
message counts by our reader), not copied from an output."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader

from replay.log import LogWriter, decode_image, open_log
from replay.log import schema as s
from replay.log.provenance import logged_scenario

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"


def test_reference_log_opens_with_anyreader() -> None:
    """rosbags decodes every message from the embedded schemas; the frames are plain
    ``sensor_msgs/msg/Image`` (mono8) in zstd chunks."""
    frames = 0
    with AnyReader([REF]) as reader:
        n = 0
        for conn, _, raw in reader.messages():
            n += 1
            if conn.topic == "/camera/image":
                img = reader.deserialize(raw, conn.msgtype)
                assert img.encoding == "mono8" and img.data.size == img.width * img.height
                frames += 1
        topics = {c.topic for c in reader.connections}
    ours = open_log(REF).topics
    assert topics == set(ours) and {"/camera/image", "/stibvs/plan"} <= topics
    assert n == sum(count for _, count in ours.values())
    assert frames == open_log(REF).steps  # one frame a step


def test_png_logs_keep_replaying(tmp_path: Path) -> None:
    """A log with PNG frames (``/camera/image/compressed``, the format before raw mono8
    frames became the default) replays and reproduces: the reference log's steps and
    frames rewritten as PNG, everything else as recorded."""
    reader = open_log(REF)
    png = tmp_path / "paper-self-352-png.mcap"
    with LogWriter(png, meta=dict(reader.meta), attachments=dict(reader.attachments),
                   image_format="png", focal_px=logged_scenario(reader).camera.focal_px) as w:
        for step in reader.iter_steps():
            w.add_step(step.record, decode_image(step))
    assert s.T_IMAGE_PNG in open_log(png).topics and s.T_IMAGE_RAW not in open_log(png).topics
    out = subprocess.run([sys.executable, "-m", "replay.cli.main", str(png), "--json",
                          "--expect-reproduce"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["reproduced"] is True


def test_reference_log_reproduces_through_the_command() -> None:
    """The real command in a subprocess: stdout must be exactly one JSON object."""
    out = subprocess.run([sys.executable, "-m", "replay.cli.main", str(REF), "--policy", "self",
                          "--json", "--expect-reproduce"], capture_output=True, text=True,
                         timeout=300)
    js = json.loads(out.stdout)
    assert out.returncode == 0, out.stderr[-2000:]
    records = [step.record for step in open_log(REF).iter_steps()]
    assert js["reproduced"] is True and js["steps"] == len(records)
    assert js["vta_calls"] == sum(1 for r in records if r.triggered)
    assert js["mpc_solves"] == sum(1 for r in records if r.plan is not None)
