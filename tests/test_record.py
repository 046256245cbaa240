"""``go2-workbench record``: MP4 + npz of one episode, the ghost, the npz reader's checks, bad command-line input.

Two short recordings with the shipped default checkpoint on a 5 cm ascend (OSMesa frames, ~25 s of CPU together).
"""

import cv2
import numpy as np
import pytest

from workbench.cli import main
from workbench.record import RecordSettings, frame_rows, load_recording, record


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """1.5 s through the command line: (mp4 path, npz path, exit code)."""
    d = tmp_path_factory.mktemp("rec")
    mp4, npz = d / "episode.mp4", d / "arrays.npz"
    rc = main(["record", "--task", "stair-ascend", "--step-height", "0.05", "--seconds", "1.5", "--out", str(mp4),
               "--npz", str(npz), "--seed", "3", "--quiet"])
    return mp4, npz, rc


@pytest.fixture(scope="module")
def ghost(tmp_path_factory):
    """1 s with a masked ghost (cloud masked from step 0) beside the seeing policy."""
    d = tmp_path_factory.mktemp("ghost")
    return record(RecordSettings(task="stair-ascend", step_height_m=0.05, seconds=1.0, ghost="masked"),
                  d / "ghost.mp4")


def read_frames(path):
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"OpenCV cannot open {path}"
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return frames, fps


def test_record_writes_an_mp4_opencv_reads_at_25_fps_640x480_with_a_moving_robot(plain):
    mp4, npz, rc = plain
    assert rc == 0
    frames, fps = read_frames(mp4)
    rec = load_recording(npz)
    assert rec.n_steps == 75  # 1.5 s at 50 Hz, the episode did not end
    assert len(frames) == len(frame_rows(rec.n_steps, 25)) == 38
    assert fps == pytest.approx(25.0)
    h, w = frames[0].shape[:2]
    assert w >= 640 and h >= 480
    diffs = [np.abs(a.astype(int) - b.astype(int)).mean() for a, b in zip(frames[:-1], frames[1:])]
    assert max(diffs) > 1.0, diffs  # consecutive frames differ: the robot moves (the camera follows it)
    # Green LiDAR hit markers and the tan stairs are in the picture.
    b, g, r = (frames[-1][..., i].astype(int) for i in range(3))
    assert ((g > 180) & (r < 120) & (b < 140)).sum() > 100
    assert ((r > 150) & (g > 110) & (g < 190) & (b < 130) & (r - b > 60)).mean() > 0.02


def test_npz_round_trips_with_metadata_and_the_robot_walks_forward(plain):
    _, npz, _ = plain
    rec = load_recording(npz)
    assert rec.n_robots == 1
    assert rec.meta["task"] == "stair-ascend" and rec.meta["step_height_m"] == pytest.approx(0.05)
    assert rec.meta["seed"] == 3 and rec.meta["ghost"] is None and rec.meta["mask_from_step"] is None
    assert rec.meta["checkpoint"].endswith(".pt")
    assert rec.base_pos_m.shape == (1, 75, 3) and rec.joint_pos_rad.shape == (1, 75, 12)
    assert rec.lidar_hits_world_m.shape == (1, 75, 96, 3) and rec.lidar_hit.shape == (1, 75, 96)
    assert rec.hidden.shape == (1, 75, 256) and np.isfinite(rec.hidden).all()
    assert np.isfinite(rec.reward).all() and rec.active.all() and not rec.masked.any()
    x = rec.base_pos_m[0, :, 0]
    assert x[-1] - x[0] > 0.3, x  # 1.5 s at the 0.5 m/s command
    assert rec.outcome(0)["label"] == "running"
    again = load_recording(npz)
    np.testing.assert_array_equal(again.base_pos_m, rec.base_pos_m)


def test_masked_ghost_starts_with_the_policy_and_then_diverges(ghost):
    rec = ghost.recording
    assert rec.n_robots == 2 and ghost.frames == 25
    assert [r["mask_step"] for r in rec.meta["robots"]] == [None, 0]
    assert rec.masked[1].all() and not rec.masked[0].any()
    np.testing.assert_allclose(rec.base_pos_m[0, 0], rec.base_pos_m[1, 0])  # same spawn, same tile
    gap = np.linalg.norm(rec.joint_pos_rad[0] - rec.joint_pos_rad[1], axis=1)
    assert gap[0] < 1e-6 and gap[-1] > 0.05, gap
    assert not np.allclose(rec.hidden[0], rec.hidden[1])
    assert load_recording(ghost.npz).n_robots == 2


def test_load_recording_rejects_malformed_and_foreign_files(tmp_path, plain):
    _, npz, _ = plain
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="not a readable"):
        load_recording(junk)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a go2-workbench recording"):
        load_recording(foreign)
    with np.load(npz) as z:
        parts = {k: z[k] for k in z.files}
    parts["base_pos_m"] = parts["base_pos_m"][:, :-1]  # one row short
    broken = tmp_path / "broken.npz"
    np.savez(broken, **parts)
    with pytest.raises(ValueError, match="base_pos_m"):
        load_recording(broken)


@pytest.mark.parametrize("args, message", [
    (["--step-height", "0.5"], "step_height_m must be in"),
    (["--checkpoint", "no/such/model_1.pt"], "does not exist"),
    (["--ghost", "nonsense"], "--ghost must be 'masked' or a checkpoint"),
    (["--seconds", "0"], "--seconds must be in"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "e.mp4"
    assert main(["record", "--out", str(out), "--quiet", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_a_ghost_with_the_same_checkpoint_unmasked_replays_the_policy_exactly(tmp_path, plain):
    ckpt = load_recording(plain[1]).meta["checkpoint"]
    out = tmp_path / "twin.mp4"
    assert main(["record", "--checkpoint", ckpt, "--ghost", ckpt, "--step-height", "0.05", "--seconds", "0.4",
                 "--out", str(out), "--quiet"]) == 0
    rec = load_recording(tmp_path / "twin.npz")
    assert rec.n_robots == 2 and rec.n_steps == 20
    for a in (rec.base_pos_m, rec.joint_pos_rad, rec.lidar_hits_world_m, rec.hidden, rec.reward):
        np.testing.assert_allclose(a[0], a[1], atol=1e-5)  # the spawn copy's yaw round trip differs by ~1e-16


def test_policies_without_a_recurrent_state_record_with_an_empty_or_nan_hidden_state(tmp_path):
    """Baseline A (an MLP) records and replays too: alone its hidden state is (1, T, 0); beside Baseline E as the
    ghost it is NaN-padded to the GRU's width while the ghost's is the GRU's."""
    from workbench.paths import SHIPPED_DIR, default_checkpoint, list_checkpoints

    a = str(list_checkpoints(SHIPPED_DIR / "baseline-a")[-1])
    alone = tmp_path / "a.mp4"
    assert main(["record", "--checkpoint", a, "--step-height", "0.05", "--seconds", "0.2", "--out", str(alone),
                 "--quiet"]) == 0
    rec = load_recording(tmp_path / "a.npz")
    assert rec.n_robots == 1 and rec.hidden.shape == (1, rec.n_steps, 0) and rec.n_steps == 10
    assert rec.base_pos_m.shape == (1, 10, 3)
    pair = tmp_path / "ae.mp4"
    res = record(RecordSettings(checkpoint=a, ghost=str(default_checkpoint()), step_height_m=0.05, seconds=0.2), pair)
    rec = res.recording
    assert rec.n_robots == 2 and rec.hidden.shape == (2, 10, 256)
    assert np.isnan(rec.hidden[0]).all() and np.isfinite(rec.hidden[1]).all()
    assert load_recording(res.npz).hidden.shape == (2, 10, 256)
