"""Issue 38, reproduce the live episode: its seed and tile shown in ``record``'s words, set from the Episode panel,
and replayed by the command line the panel shows.

The workbench side is the simulation loop driven by hand (``tick``) with the shipped default checkpoint, and the seed
panel built on a real viser server (no client), its controls used as a browser tab uses them (text edits and clicks
reach the panel's callbacks, which submit commands). The browser check of the same controls is in test_browser.py.
"""

from __future__ import annotations

import csv
import io
import shlex

import numpy as np
import pytest
import torch
import viser

from web_panels import episode
from web_panels import seed as seed_panel
from workbench import episode_seed, paths
from workbench.cli import main
from workbench.config import StairsCfg
from workbench.policy.loading import load_policy
from workbench.record import load_recording
from workbench.server.bridge import Bridge, Download, LoadCheckpoint, Pause, SeedEpisode, SetMask, SetStairs
from workbench.server.replay import StartRecording, StopRecording
from workbench.server.sim_loop import SimLoop

torch.set_num_threads(1)
TILE = SetStairs("stair-ascend", 0.12, 0.28, 7)
"""Not the workbench's first tile nor ``record``'s defaults: the command must carry all of it."""


@pytest.fixture(scope="module")
def server():
    srv = viser.ViserServer(port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture()
def sim(tmp_path):
    loop = SimLoop(Bridge(), load_policy(paths.default_checkpoint()), realtime=False, runs_root=tmp_path / "runs")
    yield loop
    loop.stop()


def settle(sim: SimLoop, cmd=None, ticks: int = 3):
    """Apply ``cmd`` (or what is queued) in the sim thread's place; the command's result."""
    fut = sim.bridge.submit(cmd) if cmd is not None else None
    for _ in range(ticks):
        sim.tick()
    return fut.result(timeout=0) if fut is not None else None


def type_into(handle, text: str) -> None:
    """What viser does when a tab sends an edit of a text box: store it, run the handle's callbacks."""
    handle._impl.value = text
    for cb in list(handle._impl.update_cb):
        cb(viser.GuiEvent(client_id=None, client=None, target=handle))


def click(group, option: str) -> None:
    """A click on ``option`` of a button group, as viser delivers it."""
    group._impl.value = option
    for cb in list(group._impl.update_cb):
        cb(viser.GuiEvent(client_id=None, client=None, target=group))


def test_the_seed_typed_in_the_panel_and_record_s_command_line_give_the_same_trajectory(sim, server, tmp_path):
    """The seed typed into the Episode panel restarts the live episode; the command line the panel then shows, run as
    it is (with a shorter --seconds), records the same trajectory: base pose within 1e-6 over the first 100 steps.
    Both recordings carry the seed."""
    settle(sim, Pause(True))
    settle(sim, TILE)
    panel = seed_panel.build(server, sim.bridge)
    type_into(panel.entry.text, "11")
    settle(sim)
    panel.update(sim.bridge.snapshot())
    live = sim.bridge.snapshot().live_seed
    assert live.seed == 11 and sim.env.episode_state(0).steps == 0
    assert live.words == "--task stair-ascend --step-height 0.12 --tread 0.28 --num-steps 7 --seed 11"
    assert live.gaps == () and panel.command.value == live.command
    assert "--seed 11" in live.command and "**11**" in panel.line.content
    ep = episode.build(server, sim.bridge)
    ep.update(sim.bridge.snapshot())
    assert ep.details.label == "Seed 11 · criteria · totals", "the seed stays in sight in the folder's title"

    settle(sim, StartRecording())
    settle(sim, Pause(False), ticks=104)
    served = load_recording(settle(sim, StopRecording(), ticks=1))
    assert served.meta["seed"] == 11 and served.n_steps >= 100 and served.outcome(0)["label"] == "running"

    words = shlex.split(panel.command.value)
    assert words[:2] == ["go2-workbench", "record"]
    out = tmp_path / "replayed.mp4"
    assert main([*words[1:], "--seconds", "2", "--fps", "25", "--out", str(out), "--quiet"]) == 0
    recorded = load_recording(out.with_suffix(".npz"))
    assert recorded.meta["seed"] == 11 and recorded.meta["tile"] == served.meta["tile"]
    np.testing.assert_allclose(recorded.base_pos_m[0, :100], served.base_pos_m[0, :100], atol=1e-6, rtol=0)
    np.testing.assert_allclose(recorded.base_quat_wxyz[0, :100], served.base_quat_wxyz[0, :100], atol=1e-6, rtol=0)
    x = served.base_pos_m[0, :100, 0]
    assert x[-1] - x[0] > 0.5, "the robot walked: a trajectory worth comparing"


def test_bad_seed_text_keeps_the_live_seed_and_sends_nothing(sim, server):
    """'abc', a negative or fractional seed or one past the range puts the live seed back in the box on that very
    edit (with the typed entries' notice text) and leaves the episode alone; an emptied box waits for a number."""
    settle(sim)
    panel = seed_panel.build(server, sim.bridge)
    sim.bridge.drain()
    live = sim.bridge.snapshot().live_seed.seed
    lo, hi = episode_seed.SEED_RANGE
    for text, why in (("abc", "is not a number"), ("-3", f"is outside {lo}-{hi}"), ("1.5", "is not a whole number"),
                      (str(hi + 1), f"is outside {lo}-{hi}")):
        type_into(panel.entry.text, text)
        assert panel.entry.text.value == str(live) and panel.entry.last.verdict == "invalid", text
        assert panel.entry.last.reason == why
        assert sim.bridge.drain() == [], f"nothing sent for {text!r}"
    type_into(panel.entry.text, "")
    assert panel.entry.text.value == "" and panel.entry.last.verdict == "pending"
    assert sim.bridge.drain() == []
    settle(sim)
    assert sim.bridge.snapshot().live_seed.seed == live


def test_next_seed_and_same_seed_again_restart_the_episode_and_a_finished_one_goes_on_to_the_next(sim, server):
    """*Same seed again* starts the running episode over from the very same state; *Next seed* moves on by one;
    an episode that ends hands over to the next seed; the box follows the live seed; the traces CSV names each
    row's seed."""
    panel = seed_panel.build(server, sim.bridge)
    settle(sim, Pause(True))
    settle(sim, SeedEpisode(seed=5))
    start = sim.env.pose(0)
    settle(sim, Pause(False), ticks=20)
    assert not np.array_equal(sim.env.pose(0), start)
    click(panel.buttons, "Same seed again")
    settle(sim, Pause(True))
    assert sim.bridge.snapshot().live_seed.seed == 5 and sim.env.episode_state(0).steps == 0
    np.testing.assert_array_equal(sim.env.pose(0), start)
    click(panel.buttons, "Next seed")
    settle(sim)
    panel.update(sim.bridge.snapshot())
    assert sim.bridge.snapshot().live_seed.seed == 6 and panel.entry.text.value == "6"
    assert not np.allclose(sim.env.pose(0)[:3], start[:3])

    settle(sim, SetStairs("stair-ascend", 0.25, 0.30, 8))  # too tall for the policy: the episode ends soon
    settle(sim, Pause(False))
    begun = sim.episodes_done
    for _ in range(1200):
        sim.tick()
        if sim.episodes_done > begun:
            break
    assert sim.episodes_done > begun, "an episode ended"
    settle(sim, Pause(True))
    assert sim.bridge.snapshot().live_seed.seed == 7, "the finished seed-6 episode handed over to seed 7"
    panel.update(sim.bridge.snapshot())
    assert panel.entry.text.value == "7"
    settle(sim, Pause(False), ticks=5)
    settle(sim, Pause(True))
    snap = sim.bridge.snapshot()
    rows = list(csv.DictReader(io.StringIO(settle(sim, Download("traces")).content.decode())))
    seeds = {int(r["global_step"]): r["episode_seed"] for r in rows}
    assert seeds[int(snap.trail_steps[-1])] == "7" and "6" in seeds.values(), "rows of both episodes, each its seed"
    assert all(v == ("7" if k > snap.episode_start_step else "6") for k, v in seeds.items())


def test_what_the_command_cannot_replay_is_said(sim, server):
    """A cloud masked from step N is part of the command; masked and back again, the command replays up to the
    unmask and says so; stairs rebuilt mid-episode, likewise; an untrained policy has no command at all."""
    settle(sim, Pause(True))
    settle(sim, SeedEpisode(seed=3))
    settle(sim, Pause(False), ticks=10)
    settle(sim, Pause(True))
    assert sim.env.episode_state(0).steps == 10
    settle(sim, SetMask(True))  # from the episode's step 10 on (rows 0-9 saw the cloud)
    ls = sim.bridge.snapshot().live_seed
    assert "--mask-from-step 10" in ls.command and ls.gaps == ()
    settle(sim, Pause(False), ticks=3)
    settle(sim, Pause(True))
    settle(sim, SetMask(False))
    ls = sim.bridge.snapshot().live_seed
    assert "--mask-from-step 10" in ls.command and any("the cloud came back at step 13" in g for g in ls.gaps)
    settle(sim, SetStairs("stair-ascend", 0.07, 0.30, 8))
    ls = sim.bridge.snapshot().live_seed
    assert "--step-height 0.05" in ls.command, "the tile the episode started on"
    assert any("stairs were rebuilt" in g for g in ls.gaps)
    settle(sim, LoadCheckpoint(None, kind="baseline-e"))
    ls = sim.bridge.snapshot().live_seed
    assert ls.command == "" and any("untrained" in g for g in ls.gaps)
    panel = seed_panel.build(server, sim.bridge)
    panel.update(sim.bridge.snapshot())
    assert "Not replayed" in panel.words.content and panel.command.value.startswith("(none")
    type_into(panel.command, "rm -rf /")
    assert panel.command.value.startswith("(none"), "the command box is for copying: edits are put back"


def test_seeded_starts_do_not_depend_on_what_the_env_drew_before_or_on_its_batch():
    """``start_episode``: the same seed gives the same start after other episodes, and robot 0 of a two-robot batch
    starts as a lone robot does; other seeds start elsewhere; a bad seed is refused with a sentence."""
    from workbench.config import EnvCfg
    from workbench.sim.env import Go2StairsEnv

    tile = episode_seed.episode_tile(StairsCfg(), "stair-descend", 0.1, 0.3, 6)
    envs = []
    for n in (1, 2):
        cfg = EnvCfg()
        cfg.num_envs, cfg.seed = n, 99
        envs.append(Go2StairsEnv(cfg, tile_sampler=lambda _e, ids: [(tile, "custom") for _ in ids]))
    try:
        lone, pair = envs
        for _ in range(3):
            lone.reset()  # other draws first
        episode_seed.start_episode(lone, 21)
        episode_seed.start_episode(pair, 21)
        np.testing.assert_array_equal(lone.pose(0), pair.pose(0))
        first = lone.pose(0)
        episode_seed.start_episode(lone, 22)
        assert np.abs(lone.pose(0)[:2] - first[:2]).max() > 1e-3
        for bad in (-1, 2**32, 1.5, "7", True):
            with pytest.raises(ValueError, match="the seed must be a whole number"):
                episode_seed.start_episode(lone, bad)
    finally:
        for e in envs:
            e.close()


def test_the_seed_after_the_last_is_the_first():
    lo, hi = episode_seed.SEED_RANGE
    assert episode_seed.next_seed(hi) == lo and episode_seed.next_seed(7) == 8 and episode_seed.next_seed(7, 0) == 7


def test_record_words_read_back_as_the_same_tile():
    """``tile_words`` gives the options that rebuild the tile exactly (no rounding of a tread like 0.28)."""
    cfg = StairsCfg()
    for args in (("stair-ascend", 0.12, 0.28, 7), ("stair-descend", 0.175, 0.31, 6), ("flat", 0.0, 0.3, 8)):
        tile = episode_seed.episode_tile(cfg, *args)
        words = episode_seed.tile_words(tile, 4)
        opts = dict(zip(words[::2], words[1::2]))
        again = episode_seed.episode_tile(cfg, opts["--task"], float(opts["--step-height"]), float(opts["--tread"]),
                                          int(opts["--num-steps"]))
        assert again == tile and opts["--seed"] == "4"


@pytest.mark.parametrize("args, message", [
    (["--seed", "-1"], "the seed must be a whole number in [0, 4294967295]"),
    (["--tread", "0.05"], "tread_m must be in"),
    (["--num-steps", "40"], "num_steps must be an integer in"),
    (["--command-vx", "9"], "--command-vx must be in"),
])
def test_record_refuses_a_bad_seed_tile_or_command_in_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "e.mp4"
    assert main(["record", "--out", str(out), "--quiet", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []
