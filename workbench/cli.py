"""``go2-workbench``: serve | train | distill | reproduce | eval | rewards | bench | screenshot | record | export |
cloud.

Imports are deferred to each subcommand so that ``--help`` is instant and a missing optional piece
(e.g. no OpenGL for ``screenshot``) only affects the command that needs it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from workbench.utils.hardware import keep_freed_memory


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train Baseline E (PointNet+GRU), Baseline A (proprio MLP) or the privileged "
                                     "teacher (MLP on proprio + velocity + reference cloud + contacts) with PPO")
    _add_request_options(p, "train")


def _add_distill(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("distill", help="distill a teacher checkpoint into Baseline E (rsl-rl Distillation, DAgger)")
    _add_request_options(p, "distill")


def _add_request_options(p: argparse.ArgumentParser, verb: str) -> None:
    """One option per ``TrainRequest`` field (its default and help), plus ``--reward NAME=VALUE`` (sugar for
    ``--set reward.NAME=VALUE``). ``distill`` names the policy ``--student`` and requires ``--teacher`` unless it ``--resume``s a run."""
    import dataclasses
    import typing

    from workbench.train.request import TrainRequest, cli_flag

    hints = typing.get_type_hints(TrainRequest)
    for f in dataclasses.fields(TrainRequest):
        flag, help_ = cli_flag(f, verb), f.metadata["help"]
        if f.name in ("teacher", "descent_teacher"):
            if verb == "distill":  # required unless --resume continues a distillation run (checked in _run_train)
                p.add_argument(flag, dest=f.name, default=None, help=help_)
            continue
        if f.name == "policy":
            choices = ["baseline-e"] if verb == "distill" else list(TrainRequest.POLICIES)
            p.add_argument(flag, dest=f.name, default=f.default, choices=choices, help=help_)
        elif isinstance(f.default, bool):
            p.add_argument(flag, dest=f.name, action="store_true", help=help_)
        elif isinstance(f.default, tuple):
            p.add_argument(flag, dest=f.name, action="append", default=[], metavar=f.metadata.get("metavar"),
                           help=help_)
        else:
            kind = next(t for t in typing.get_args(hints[f.name]) or (hints[f.name],) if t is not type(None))
            p.add_argument(flag, dest=f.name, type=kind, default=f.default, choices=f.metadata.get("choices"),
                           help=help_)
    p.add_argument("--reward", action="append", default=[], metavar="NAME=VALUE",
                   help="override a reward weight of a new run (repeatable), e.g. --reward foot_lift=0.5")


def request_from_args(a: argparse.Namespace):
    """The ``TrainRequest`` a parsed ``train`` / ``distill`` command line describes."""
    import dataclasses

    from workbench.train.request import TrainRequest

    given = {f.name: getattr(a, f.name) for f in dataclasses.fields(TrainRequest) if hasattr(a, f.name)}
    given["overrides"] = tuple(f"reward.{r}" for r in a.reward) + tuple(a.overrides)
    given["algo_overrides"] = tuple(a.algo_overrides)
    return TrainRequest(**given)


def _run_train(a: argparse.Namespace) -> int:
    from workbench.train.run import train

    if a.cmd == "distill" and not (a.teacher or a.resume):
        raise ValueError("distill needs --teacher CKPT (a new run) or --resume RUN (continue a distillation run)")
    path = train(request_from_args(a))
    print(f"checkpoint: {path}")
    return 0


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="rebuild a shipped checkpoint from scratch: its recipe.json's train / distill "
                                         "stages, resumable stage by stage (workbench.train.reproduce)")
    p.add_argument("name", nargs="?", default=None, help="shipped checkpoint (--list shows them) or a recipe file")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every stage's iterations (at least 1 each)")
    p.add_argument("--envs", type=int, default=None, help="every stage's env count instead of the recipe's")
    p.add_argument("--out", default=None, help="where the stages run (default runs/reproduce/<name>/<stage>/)")
    p.add_argument("--list", action="store_true", help="list the shipped checkpoints with a recipe and their stages")
    p.add_argument("--dry-run", action="store_true", help="print each stage's command (and which are done)")


def _run_reproduce(a: argparse.Namespace) -> int:
    from workbench.train.reproduce import main as reproduce

    return reproduce(a.name, scale=a.scale, out=a.out, envs=a.envs, list_=a.list, dry_run=a.dry_run)


def _add_rewards(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rewards", help="reward per second of each term, standing vs walking, on each terrain level")
    p.add_argument("--checkpoint", default=None,
                   help="the walker (default: the shipped teacher, checkpoints/teacher; its env settings are used)")
    p.add_argument("--scripted", action="store_true", help="walk with the scripted open-loop trot instead")
    p.add_argument("--levels", default=None, help="comma-separated levels (default: all)")
    p.add_argument("--seconds", type=float, default=12.0,
                   help="simulated seconds per level and behaviour (a walker reaches the first riser after ~3.6 s)")
    p.add_argument("--step-height", type=float, default=None, metavar="M",
                   help="instead of the levels: one ascent of risers this high (e.g. 0.22)")
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--out", default=None, help="also write the markdown table here")


def _run_rewards(a: argparse.Namespace) -> int:
    from pathlib import Path

    from workbench.config import EnvCfg
    from workbench.policy.loading import policy_env_cfg
    from workbench.train.reward_table import choose_walker, format_table, reward_table, standing_pays_more

    policy, label = choose_walker(a.checkpoint, scripted=a.scripted)
    cfg = (policy_env_cfg(policy) if a.checkpoint else None) or EnvCfg()  # a named walker: its own settings
    cfg.sim.num_threads = 1
    try:
        levels = [int(x) for x in a.levels.split(",")] if a.levels else None
    except ValueError:
        raise ValueError(f"--levels must be comma-separated integers, got {a.levels!r}") from None
    if levels is not None and not all(0 <= lv < len(cfg.curriculum.levels) for lv in levels):
        raise ValueError(f"--levels must lie in 0..{len(cfg.curriculum.levels) - 1}, got {levels}")
    if not (a.seconds > 0 and a.envs >= 1):
        raise ValueError("--seconds must be > 0 and --envs >= 1")
    if a.step_height is not None and not 0.0 < a.step_height <= cfg.stairs.max_step_height_m:
        raise ValueError(f"--step-height must be in (0, {cfg.stairs.max_step_height_m}] m, got {a.step_height}")
    rows = reward_table(cfg, policy, levels, a.seconds, a.envs, step_height_m=a.step_height)
    text = format_table(rows, label)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    bad = standing_pays_more(rows)
    if bad:
        print(f"warning: standing pays at least as much as walking on levels {bad}", file=sys.stderr)
    return 0


def _add_screenshot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("screenshot", help="render an offscreen MuJoCo frame (OSMesa) with LiDAR hits")
    p.add_argument("--task", default="stair-ascend", choices=["stair-ascend", "stair-descend", "flat"])
    p.add_argument("--step-height", type=float, default=0.15, help="m")
    p.add_argument("--tread", type=float, default=0.30, help="m")
    p.add_argument("--num-steps", type=int, default=8)
    p.add_argument("--sim-steps", type=int, default=25, help="control steps to settle before the frame")
    p.add_argument("--reference", action="store_true", help="also draw the reference cloud")
    p.add_argument("--out", default="shot.png")


def _run_screenshot(a: argparse.Namespace) -> int:
    from workbench.render import screenshot

    screenshot(a.task, a.step_height, a.out, steps=a.sim_steps, tread_m=a.tread, num_steps=a.num_steps,
               show_reference=a.reference)
    print(f"wrote {a.out}")
    return 0


def _add_record(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record one episode on one stair tile as an MP4 (OSMesa) and a replayable .npz")
    p.add_argument("--checkpoint", default=None, help="policy (default: the shipped checkpoint)")
    p.add_argument("--task", default="stair-ascend", choices=["stair-ascend", "stair-descend", "flat"])
    p.add_argument("--step-height", type=float, default=0.08, help="m")
    p.add_argument("--tread", type=float, default=None, help="m (default: the stairs config's)")
    p.add_argument("--num-steps", type=int, default=None, help="default: the stairs config's")
    p.add_argument("--command-vx", type=float, default=None, help="forward speed command (m/s; default: the paper's)")
    p.add_argument("--seconds", type=float, default=6.0, help="episode time to record (s)")
    p.add_argument("--out", default="episode.mp4", help="the MP4 (the .npz goes beside it unless --npz)")
    p.add_argument("--npz", default=None, help="where to write the recording's arrays")
    p.add_argument("--mask-from-step", type=int, default=None,
                   help="zero the point cloud from this control step on (with --ghost masked: the ghost's)")
    p.add_argument("--ghost", default=None, metavar="CKPT2|masked",
                   help="a second robot on the same tile and spawn: another checkpoint, or this one with the cloud "
                        "masked")
    p.add_argument("--seed", type=int, default=0, help="the episode's seed (its spawn noise), as serve's Episode panel "
                                                      "shows it")
    p.add_argument("--fps", type=int, default=25, choices=[25, 50], help="video frames per second of episode time")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _run_record(a: argparse.Namespace) -> int:
    from workbench.record import RecordSettings, record

    s = RecordSettings(checkpoint=a.checkpoint, task=a.task, step_height_m=a.step_height, seconds=a.seconds,
                       seed=a.seed, mask_from_step=a.mask_from_step, ghost=a.ghost, fps=a.fps, tread_m=a.tread,
                       num_steps=a.num_steps, command_vx_mps=a.command_vx)
    res = record(s, a.out, a.npz, progress=not a.quiet)
    rec = res.recording
    outcomes = ", ".join(f"{r['label']}: {r['outcome']['label']}" for r in rec.meta["robots"])
    print(f"wrote {res.mp4} ({res.frames} frames, {a.fps} fps, {rec.n_steps * rec.meta['dt_s']:.2f} s) and {res.npz}; "
          f"{outcomes}")
    return 0


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="speed benchmarks (not tests)")
    p.add_argument("what", choices=["sim", "train", "serve", "eval", "profile"])
    p.add_argument("--quick", action="store_true", help="shorter measurements")


def _run_bench(a: argparse.Namespace) -> int:
    from workbench import bench

    fn = getattr(bench, f"bench_{a.what}", None)
    if fn is None:
        raise RuntimeError(f"benchmark {a.what!r} is not available in this build")
    return fn(quick=a.quick)


def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="the paper's evaluation protocol (Tables I/II)")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--task", default="stair-ascend", choices=["stair-ascend", "stair-descend"])
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--envs", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--mask-pc", action="store_true", help="zero the point cloud at inference (blind PC)")
    p.add_argument("--mask-from-step", type=int, default=None, help="mask the cloud from this control step on")
    p.add_argument("--table", action="store_true", help="run the paper's three settings on both tasks")
    p.add_argument("--baseline-a", default=None, help="Baseline A checkpoint for --table")
    p.add_argument("--sweep", action="store_true", help="step-height sweep (0.02..0.25 m) instead of the groups")
    p.add_argument("--probes", action="store_true", help="fit hidden-state probes and save them beside the checkpoint")
    p.add_argument("--risers", action="store_true",
                   help="what limits the climb: StairAscend in 1 cm riser bins (14-25 cm), the first shape to touch "
                        "the terrain, trunk pitch and height at the first riser, front-foot swing apex")
    p.add_argument("--persistence", action="store_true",
                   help="masked windows: success and falls against the window's length D on medium and hard ascents "
                        "and descents, with Baseline A (--baseline-a) and the no-memory reference; --episodes per "
                        "group, D and reference")
    p.add_argument("--windows", default=None, metavar="S,...", help="--persistence window lengths D (s; default "
                   "0.1,0.2,0.3,0.5,1,3)")
    p.add_argument("--window-event", default="riser", metavar="riser|mid-flight|time:S",
                   help="where a masked window opens: the front feet at the first riser, the base at the middle of "
                        "the flight, or S seconds into the episode")
    p.add_argument("--out", default=None,
                   help="output folder (default: eval/ beside a run's checkpoint, runs/eval/<name>/ for a shipped one)")
    p.add_argument("--overwrite", action="store_true",
                   help="allow writing into the shipped checkpoints/ folder (its tables, probes and PCA)")
    p.add_argument("--probe-episodes", type=int, default=96, help="episodes per probe rollout (visible, masked)")
    p.add_argument("--sim-threads", type=int, default=1, help="MuJoCo batch threads")
    p.add_argument("--fall-contacts", default=None, metavar="BODY,...",
                   help="judge falls on these bodies' terrain contacts instead of the training config's (trunk and "
                        "thighs): 'base' is Isaac Lab's base_contact termination")
    p.add_argument("--contacts", default=None, metavar="NAME",
                   help="judge under this named contact model instead of the one the policy trained with: "
                        "description (the Go2 description's: elliptic, impratio 100, foot condim 6; the default), "
                        "pyramidal, pyramidal-impratio1, elliptic-condim3 (workbench.config.CONTACT_SETTINGS)")
    p.add_argument("--judge", default="strict", choices=["strict", "paper"],
                   help="what counts as a fall: strict (the headline: trunk, head or thigh contact, base below 0.12 m, "
                        "tilt over 1 rad) or paper (the paper's Isaac Lab terminations: trunk-box contact or tilt over "
                        "0.8 rad; workbench.config.JUDGES)")
    p.add_argument("--stair-width", type=float, default=None, metavar="M",
                   help="every flight this wide (m, 0.3-4; default the protocol's 4 m), e.g. 1.0 for narrow flights")
    p.add_argument("--device", default="cpu", help="torch device of the policy: cpu or cuda")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _run_eval(a: argparse.Namespace) -> int:
    from workbench.eval import cli as eval_cli

    return eval_cli.run(a)


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a checkpoint's policy for a robot-side runtime (ONNX, torch.export, "
                                      "TorchScript where torch has it), each checked against the eager policy")
    p.add_argument("--checkpoint", default=None, help="model_<it>.pt or its folder (default: the shipped default)")
    p.add_argument("--out", default=None, help="output folder (default: export/ beside the checkpoint)")
    p.add_argument("--formats", default="onnx,torch-export,torchscript",
                   help="comma-separated: onnx (policy.onnx, the file to deploy), torch-export (policy.pt2), "
                        "torchscript (policy.pt; skipped where torch has no TorchScript)")
    p.add_argument("--steps", type=int, default=None,
                   help="control steps of the golden trajectory (a medium ascent) each export is checked on "
                        "(default 300)")


def _run_export(a: argparse.Namespace) -> int:
    from pathlib import Path

    from workbench.eval.protocol import resolve_checkpoint
    from workbench.paths import default_checkpoint
    from workbench.policy.export import GOLDEN_STEPS, export_policy
    from workbench.policy.loading import load_policy, policy_env_cfg

    steps = GOLDEN_STEPS if a.steps is None else a.steps
    if steps < 1:
        raise ValueError(f"--steps must be >= 1, got {steps}")
    ckpt = resolve_checkpoint(a.checkpoint) if a.checkpoint else default_checkpoint()
    if ckpt is None:
        raise FileNotFoundError("no --checkpoint given and no shipped default checkpoint found")
    policy = load_policy(ckpt)
    out = Path(a.out) if a.out else Path(ckpt).parent / "export"
    formats = tuple(f.strip() for f in a.formats.split(",") if f.strip())
    results = export_policy(policy, policy_env_cfg(policy), out, formats, steps=steps)
    manifest = json.loads((out / "export.json").read_text())
    checked = manifest["checked_steps"]
    for r in results:
        if r.skipped:
            print(f"{r.format}: skipped: {r.skipped}")
        else:
            print(f"{r.format}: {r.path} (inputs {r.inputs}, outputs {r.outputs}; max |exported - eager| "
                  f"{r.max_abs_diff:.2g} over {checked} steps)")
    print(f"wrote {out / 'export.json'} (the deployment contract, version {manifest['contract_version']}), "
          f"{out / manifest['golden']['file']} and {out / manifest['cloud_adapter']}")
    if "onnx" in formats:
        print(f"deploy {out / 'policy.onnx'}")
    return 0


def _add_cloud(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cloud", help="turn a dense sensor-frame point cloud (a Mid-360 driver's) into the policy's "
                                     "96 points, in its ray order and base frame (per ray: the nearest return within "
                                     "--window-deg, else the miss value)")
    p.add_argument("--export", required=True, help="an export folder (its export.json)")
    p.add_argument("--cloud", required=True, help="the cloud in the sensor frame: .npy (M, >=3) or x y z text")
    p.add_argument("--out", required=True, help="the (96, 3) float32 base-frame points (.npy)")
    p.add_argument("--window-deg", type=float, default=None)
    p.add_argument("--min-range-m", type=float, default=None)


def _run_cloud(a: argparse.Namespace) -> int:
    from workbench.sensors import cloud_adapter

    argv = ["--export", a.export, "--cloud", a.cloud, "--out", a.out]
    for flag, value in (("--window-deg", a.window_deg), ("--min-range-m", a.min_range_m)):
        if value is not None:
            argv += [flag, str(value)]
    return cloud_adapter.main(argv)


def _port(text: str) -> int:
    """A TCP port for ``serve --port`` (0: any free one)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0 to 65535 (0: any free one), got {port}")
    return port


def _add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="start the web workbench (viser)")
    p.add_argument("--checkpoint", default=None, help="policy to run (default: the shipped checkpoint)")
    p.add_argument("--port", type=_port, default=8080,
                   help="port to listen on (default 8080; a taken port moves on to the next free one, 0 any free one)")
    p.add_argument("--host", default="127.0.0.1")


def _run_serve(a: argparse.Namespace) -> int:
    from workbench.app import serve

    return serve(checkpoint=a.checkpoint, host=a.host, port=a.port)


def build_parser() -> argparse.ArgumentParser:
    """The ``go2-workbench`` command line with every subcommand."""
    parser = argparse.ArgumentParser(prog="go2-workbench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    for add in (_add_serve, _add_train, _add_distill, _add_reproduce, _add_eval, _add_rewards, _add_bench,
                _add_screenshot, _add_record, _add_export, _add_cloud):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # Idle OpenMP workers sleep instead of spinning (set before torch loads, which the subcommands do lazily): on 2
    # cores shared with MuJoCo's threads or another process, a PPO update at N = 64 took 2.9 s spinning against
    # 0.95 s passive, beside one busy process (issue 10's measurement; bench train has a loaded row).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    keep_freed_memory()  # large per-step buffers reuse the heap instead of page-faulting fresh mappings
    a = build_parser().parse_args(argv)
    run = {"serve": _run_serve, "train": _run_train, "distill": _run_train, "eval": _run_eval, "rewards": _run_rewards, "bench": _run_bench,
           "screenshot": _run_screenshot, "record": _run_record, "reproduce": _run_reproduce,
           "export": _run_export, "cloud": _run_cloud}[a.cmd]
    try:
        return int(run(a) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, FileNotFoundError, OSError, RuntimeError) as exc:
        print(f"go2-workbench {a.cmd}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
