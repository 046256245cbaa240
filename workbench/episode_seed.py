"""An episode from its seed: the one way ``go2-workbench record --seed S`` and the workbench's live episode start one,
so that the live episode can be named in ``record``'s words and replayed by it.

Under the evaluation settings (fixed forward command, the LiDAR cloud, no observation noise, no randomisation:
``eval.protocol.eval_env_cfg``, ``server.sim_loop.server_env_cfg``) an episode is fixed by

* its tile: task, step height, tread and number of steps (``episode_tile``: no random draw), and
* its seed: every per-episode draw of the env (spawn noise: base x +-0.2 m, y +-0.3 m, yaw +-0.1 rad) comes from
  ``np.random.default_rng(seed)`` (``start_episode``, ``Go2StairsEnv.reset_seeded``), whatever the env drew before
  and however many robots share its batch.

With the same policy, command and cloud mask the trajectory is then the same in ``record`` and in ``serve``
(``tests/test_episode_seed.py``: the base pose within 1e-6 over the first 100 steps). ``replay_command`` writes the
``record`` command line of a live episode and ``replay_gaps`` says what of the episode it does not replay.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import numpy as np

from workbench.eval.protocol import PAPER_COMMAND_VX_MPS
from workbench.terrain.stairs import StairGeometry, make_stairs

SEED_RANGE = (0, 2**32 - 1)
"""Seeds an episode takes (``numpy.random.default_rng`` takes non-negative integers; these fit 32 bits)."""


def check_seed(seed: Any) -> int:
    """``seed`` as an int, or ``ValueError`` saying which seeds there are."""
    lo, hi = SEED_RANGE
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not lo <= int(seed) <= hi:
        raise ValueError(f"the seed must be a whole number in [{lo}, {hi}], got {seed!r}")
    return int(seed)


def next_seed(seed: int, offset: int = 1) -> int:
    """``seed + offset``, wrapped into ``SEED_RANGE`` (after the last seed comes the first)."""
    lo, hi = SEED_RANGE
    return lo + (int(seed) + int(offset) - lo) % (hi - lo + 1)


def episode_tile(stairs_cfg: Any, task: str, step_height_m: float, tread_m: float | None = None,
                 num_steps: int | None = None) -> StairGeometry:
    """The tile of an episode (``TerrainError`` names a bad parameter); tread and count default to ``stairs_cfg``'s."""
    return make_stairs(stairs_cfg, task, float(step_height_m), np.random.default_rng(0), tread_m=tread_m,
                       num_steps=None if num_steps is None else int(num_steps))  # a given height draws nothing


def start_episode(env: Any, seed: int, robot: int = 0) -> None:
    """Robot ``robot`` of ``env`` starts episode ``seed`` on its tile sampler's tile (its observation refreshed)."""
    env.reset_seeded(np.array([robot]), check_seed(seed))


def _num(x: float) -> str:
    return repr(round(float(x), 9))  # the shortest text that reads back as the value (0.3, not 0.30000000000000004)


def tile_words(tile: StairGeometry, seed: int | None) -> list[str]:
    """The options of ``record`` that name ``tile`` and ``seed`` (``--task ... --seed S``; no ``--seed`` for None)."""
    words = ["--task", tile.task, "--step-height", _num(tile.step_height_m), "--tread", _num(tile.tread_m),
             "--num-steps", str(int(tile.num_steps))]  # a flat tile's tread and count too: the same tile, exactly
    return words + ([] if seed is None else ["--seed", str(int(seed))])


def mask_span(masked_at_start: bool, changes: list[tuple[int, bool]]) -> tuple[int | None, int | None]:
    """(first masked control step, the step the cloud came back after it; None: never) of an episode whose cloud was
    ``masked_at_start`` and then changed at ``changes``: (episode step from which the change applies, masked)."""
    first = 0 if masked_at_start else next((k for k, m in changes if m), None)
    back = None if first is None else next((k for k, m in changes if not m and k >= first), None)
    return first, back


def shown_path(path: str, cwd: Path) -> str:
    """``path`` relative to ``cwd`` where it lies inside it (the command then runs from there), else as given."""
    try:
        return str(Path(path).resolve().relative_to(Path(cwd).resolve()))
    except ValueError:
        return str(path)


def replay_command(checkpoint: str | None, tile: StairGeometry, seed: int | None, seconds: float,
                   mask_from_step: int | None = None, command_vx_mps: float | None = None) -> str:
    """The ``go2-workbench record`` command line that replays an episode ('' when none can: no checkpoint file, or
    no seed); ``command_vx_mps`` None: the paper's command, ``record``'s default."""
    if checkpoint is None or seed is None:
        return ""
    words = ["go2-workbench", "record", "--checkpoint", str(checkpoint), *tile_words(tile, seed),
             "--seconds", f"{float(seconds):g}"]
    if mask_from_step is not None:
        words += ["--mask-from-step", str(int(mask_from_step))]
    if command_vx_mps is not None and abs(float(command_vx_mps) - PAPER_COMMAND_VX_MPS) > 1e-12:
        words += ["--command-vx", _num(command_vx_mps)]
    return shlex.join(words)


def replay_gaps(*, checkpoint: str | None, seed_from: str | None, unmasked_after: int | None,
                stairs_changed: bool) -> list[str]:
    """What ``replay_command`` does not replay of an episode, in words (empty: it replays it whole). ``seed_from``:
    where a spawn that no seed drew came from; ``unmasked_after``: the step the cloud came back after a mask."""
    gaps = []
    if checkpoint is None:
        gaps.append("an untrained policy's weights are in no file `record` could load: train or pick a checkpoint")
    if seed_from is not None:
        gaps.append(f"this episode starts at {seed_from}, not from a seed: *Next seed* or *Same seed again* "
                    "starts one that `record` can replay")
    if unmasked_after is not None:
        gaps.append(f"the cloud came back at step {unmasked_after}; `record` masks from one step to the end, so the "
                    "command replays the episode up to there")
    if stairs_changed:
        gaps.append("the stairs were rebuilt during this episode; the command replays it on the tile it started on, "
                    "up to the change")
    return gaps
