"""Deployment from the export folder alone: ``export.json`` is the whole contract, read from the config and MJCF the
policy trained with (and refused where it cannot be backed); the golden trajectory checks a runtime; the reference
client in ``examples/`` (no workbench import) builds the env's observation and climbs as ``eval`` does; the cloud
adapter turns a dense sensor cloud into the policy's 96 points."""

from __future__ import annotations

import ast
import copy
import dataclasses
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from workbench import cli
from workbench.config import GO2_XML
from workbench.paths import SHIPPED_DIR
from workbench.policy import export
from workbench.policy.contract import ContractError, build_contract
from workbench.policy.loading import load_policy, policy_env_cfg
from workbench.sensors import cloud_adapter
from workbench.sim.env import SPAWN_HEIGHT_M, Go2StairsEnv

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"
ALLOWED_IMPORTS = {"numpy", "mujoco", "onnxruntime"}
"""What examples/ and the shipped cloud adapter may import besides the standard library."""


def _client():
    spec = importlib.util.spec_from_file_location("go2_client", EXAMPLES / "go2_client.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["go2_client"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def gc():
    return _client()


@pytest.fixture(scope="module")
def policy():
    return load_policy(sorted((SHIPPED_DIR / "baseline-e").glob("model_*.pt"))[-1])


@pytest.fixture(scope="module")
def exported(policy, tmp_path_factory):
    """The shipped Baseline E exported once (ONNX only), with its contract and golden trajectory."""
    out = tmp_path_factory.mktemp("export")
    export.export_policy(policy, policy_env_cfg(policy), out, formats=("onnx",))
    return out, json.loads((out / "export.json").read_text())


def _contract(policy, cfg):
    return build_contract(policy, cfg, policy.actor.as_onnx(), 0.5, SPAWN_HEIGHT_M)


def test_the_contract_says_everything_a_client_needs(exported):
    out, c = exported
    assert c["contract_version"] == 1 and c["deploy"] == "policy.onnx"
    groups = c["observation"]["groups"]
    assert [g["name"] for g in groups] == ["proprio", "policy_pc"] and c["observation"]["dim"] == 333
    terms = {t["name"]: t for g in groups for t in g["terms"]}
    assert terms["joint_pos"]["columns"] == [9, 21] and terms["points"]["columns"] == [45, 333]
    assert terms["base_ang_vel"]["normalised_in_graph"] and not terms["points"]["normalised_in_graph"]
    assert all({"units", "frame", "scale", "meaning"} <= set(t) for t in terms.values())
    assert c["joints"]["names"][:3] == ["FR_hip_joint", "FR_thigh_joint", "FR_calf_joint"]
    assert c["action"]["clamp_required"] and c["action"]["target_clamp_rad"][2] == [-2.7227, -0.83776]
    assert c["control"]["rate_hz"] == 50.0 and c["control"]["kp_nm_per_rad"][0] == 25.0
    assert c["control"]["torque_limit_nm"][2] == [-45.43, 45.43]
    lidar = c["lidar"]
    dirs = np.asarray(lidar["ray_directions_sensor"])
    assert dirs.shape == (96, 3) and np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    assert np.isclose(np.degrees(np.arcsin(dirs[0, 2])), lidar["elevations_deg"][0])  # elevation-major
    assert np.isclose(np.degrees(np.arctan2(dirs[1, 1], dirs[1, 0])), lidar["azimuths_deg"][1])
    assert lidar["max_range_m"] == 4.0 and lidar["mount"]["position_m"] == [0.29515, -3e-05, 0.16297]
    assert c["hidden_state"]["shape"] == [1, 1, 256] and c["hidden_state"]["start"] == "zeros"
    t = c["trained_on"]
    assert t["contact_model"]["cone"] == "elliptic" and t["stairs"]["flight_width_m"] == 4.0
    assert t["stairs"]["step_height_m"] == [0.0, 0.25] and len(t["robot_model"]["sha256"]) == 64
    assert (out / "cloud_adapter.py").read_text() == Path(cloud_adapter.__file__).read_text()
    assert (out / "golden.npz").stat().st_size < 3e6


def test_every_field_follows_the_config_and_the_mjcf(policy, tmp_path):
    """Change the config and the MJCF: the contract changes with them (nothing in it is typed a second time)."""
    cfg = policy_env_cfg(policy)
    cfg.action.scale, cfg.command.heading_stiffness, cfg.lidar.max_range_m = 0.3, 2.0, 3.5
    cfg.lidar.elevation_min_deg = -5.0
    xml = tmp_path / "go2.xml"
    xml.write_text(GO2_XML.read_text().replace('kp="25" kv="0.5"', 'kp="30" kv="0.7"'))
    cfg.sim.xml_path = str(xml)
    c = _contract(policy, cfg)
    assert c["action"]["scale"] == 0.3 and c["command"]["yaw_rate_radps"]["heading_stiffness"] == 2.0
    assert c["lidar"]["max_range_m"] == 3.5 and c["lidar"]["elevations_deg"][0] == -5.0
    assert c["control"]["kp_nm_per_rad"] == [30.0] * 12 and c["control"]["kd_nm_s_per_rad"] == [0.7] * 12
    assert c["trained_on"]["robot_model"]["sha256"] != _contract(policy, policy_env_cfg(policy))[
        "trained_on"]["robot_model"]["sha256"]


def test_export_refuses_a_contract_it_cannot_back_and_writes_nothing(policy, tmp_path):
    cfg = policy_env_cfg(policy)
    with pytest.raises(ContractError, match="no env config"):
        export.export_policy(policy, None, tmp_path / "a")
    wide = copy.deepcopy(cfg)
    wide.lidar.num_azimuth = wide.reference.num_x = 10
    with pytest.raises(ContractError, match="policy_pc"):
        export.export_policy(policy, wide, tmp_path / "b")
    motor = tmp_path / "motor.xml"  # torque motors: no servo gains, no target clamp to state
    motor.write_text(GO2_XML.read_text().replace("<position ", "<motor ").replace('kp="25" kv="0.5" ', ""))
    with pytest.raises(ContractError, match="not a position servo"):
        export.export_policy(policy, dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, xml_path=str(motor))),
                             tmp_path / "c")
    assert not any((tmp_path / d).exists() for d in "abc")


def test_the_golden_trajectory_checks_a_runtime(exported):
    """policy.onnx fed the golden inputs gives the golden outputs within the stated tolerance, and a wrong
    observation (one column off) does not."""
    import onnxruntime

    out, c = exported
    g = np.load(out / "golden.npz")
    assert c["golden"]["steps"] == len(g["obs"]) == export.GOLDEN_STEPS
    assert set(c["golden"]["arrays"]) == set(g.files) and np.all(g["h_in"][0] == 0)
    assert np.array_equal(g["h_in"][1:], g["h_out"][:-1])
    session = onnxruntime.InferenceSession(str(out / "policy.onnx"), providers=["CPUExecutionProvider"])
    tol, worst, shifted = c["golden"]["output_tolerance"], 0.0, 0.0
    for t in range(0, len(g["obs"]), 10):
        actions, h_out, vel = session.run(None, {"obs": g["obs"][t:t + 1], "h_in": g["h_in"][t]})
        worst = max(worst, np.abs(actions[0] - g["actions"][t]).max(), np.abs(h_out - g["h_out"][t]).max(),
                    np.abs(vel[0] - g["vel_est"][t]).max())
        wrong = np.roll(g["obs"][t:t + 1], 1, axis=1)
        shifted = max(shifted, np.abs(session.run(None, {"obs": wrong, "h_in": g["h_in"][t]})[0][0]
                                      - g["actions"][t]).max())
    assert worst <= tol < shifted


def test_the_client_builds_the_golden_observations_from_its_states(exported, gc):
    out, c = exported
    g = np.load(out / "golden.npz")
    tile = c["golden"]["tile"]
    stairs = gc.Staircase(tile["step_height_m"], tile["tread_m"], tile["num_steps"], tile["stair_width_m"],
                          tile["stairs_start_x_m"], -tile["tile_length_m"] / 2, tile["tile_length_m"] / 2)
    scene = gc.build_scene(GO2_XML, c, stairs)
    worst = 0.0
    for t in range(len(g["obs"])):
        scene.data.qpos[:], scene.data.qvel[:] = g["qpos"][t], g["qvel"][t]
        mujoco.mj_forward(scene.model, scene.data)
        last = np.zeros(12) if t == 0 else gc.joint_targets(c, g["actions"][t - 1].astype(np.float64))[0]
        obs = gc.observation(scene, c, last, c["golden"]["heading_rad"], c["golden"]["command_vx_mps"])
        worst = max(worst, float(np.abs(obs - g["obs"][t]).max()))
    assert worst <= c["golden"]["obs_tolerance"]


def test_the_client_observation_equals_the_env_over_an_episode(exported, policy, gc):
    """The env steps one whole medium ascent with the policy; at every step the client, given the env's state on its
    own scene (the project's MJCF, its own staircase), builds the same observation within 1e-5."""
    out, c = exported
    cfg = policy_env_cfg(policy)
    cfg.num_envs, cfg.seed, cfg.task, cfg.difficulty, cfg.curriculum.enabled = 1, 3, "stair-ascend", "medium", False
    cfg.sim.num_threads, cfg.command.fixed_vx_mps = 1, 0.5
    env = Go2StairsEnv(cfg)
    try:
        env.reset()
        state = env.episode_state(0)
        t = state.tile
        scene = gc.build_scene(GO2_XML, c, gc.Staircase(t.step_height_m, t.tread_m, t.num_steps, t.stair_width_m,
                                                         t.stairs_start_x_m, -t.tile_length_m / 2,
                                                         t.tile_length_m / 2))
        policy.reset(1)
        last, worst, steps = np.zeros(12), 0.0, 0
        while True:
            obs = env.get_observations()
            data = env.get_data(0)
            scene.data.qpos[:], scene.data.qvel[:] = data.qpos, data.qvel
            mujoco.mj_forward(scene.model, scene.data)
            mine = gc.observation(scene, c, last, state.heading_rad, state.command_vx_mps)
            worst = max(worst, float(np.abs(mine - export.concat_obs(policy.actor, obs)[0].numpy()).max()))
            actions = policy.act(obs)
            last = gc.joint_targets(c, actions[0].numpy().astype(np.float64))[0]
            _, _, done, _ = env.step(actions)
            steps += 1
            if bool(done[0]):
                break
    finally:
        env.close()
    assert steps > 300 and worst <= 1e-5


def compare_with_eval(policy, gc, export_dir: Path, episodes: int, seed: int = 0, envs: int = 4):
    """(eval's successes, the client's successes) on the same medium-ascent tiles and start poses."""
    from workbench.eval.protocol import EvalSettings, group_cells, run_protocol

    contract, session = gc.load_export(export_dir)
    result = run_protocol(policy, EvalSettings(task="stair-ascend", episodes=episodes, envs=min(envs, episodes),
                                               seed=seed, cells=group_cells(("medium",)), blind_stats=False))
    ours = 0
    for tile in result.schedule:
        g = tile.geom
        stairs = gc.Staircase(g.step_height_m, g.tread_m, g.num_steps, g.stair_width_m, g.stairs_start_x_m,
                              -g.tile_length_m / 2, g.tile_length_m / 2)
        q = result.spawn_qpos[tile.index]
        yaw = float(np.arctan2(2 * (q[3] * q[6] + q[4] * q[5]), 1 - 2 * (q[5] ** 2 + q[6] ** 2)))
        ours += gc.run_episode(gc.build_scene(GO2_XML, contract, stairs), contract, session,
                               (float(q[0]), float(q[1]), yaw)).success
    return sum(r.success for r in result.records), ours


def test_the_client_climbs_medium_flights_as_eval_does(exported, policy, gc):
    """Eight medium ascents (eval's tiles and start poses): the client's successes within one episode of eval's
    (the 10-point target needs more episodes than CI affords; the report measures 40)."""
    theirs, ours = compare_with_eval(policy, gc, exported[0], episodes=8)
    assert theirs >= 6 and abs(theirs - ours) <= 1


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module":
            names.add("<dynamic>")
    return names


def test_examples_and_the_cloud_adapter_import_nothing_of_workbench(exported):
    files = sorted(EXAMPLES.glob("*.py")) + [Path(cloud_adapter.__file__)]
    assert len(files) >= 2
    for f in files:
        extra = _imports(f) - set(sys.stdlib_module_names) - ALLOWED_IMPORTS - {"__future__"}
        assert not extra, f"{f.name} imports {extra}"
    # And at run time, with workbench and web_panels made unimportable: one episode from the export folder alone.
    code = ("import runpy, sys; sys.modules['workbench'] = sys.modules['web_panels'] = None; "
            f"sys.argv = ['go2_client', '--export', {str(exported[0])!r}, '--mjcf', {str(GO2_XML)!r}, "
            "'--episodes', '1']; runpy.run_path(" + repr(str(EXAMPLES / "go2_client.py")) + ", run_name='__main__')")
    run = subprocess.run([sys.executable, "-c", code], cwd=exported[0], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "episode 1:" in run.stdout and "/1 successes" in run.stdout


def _dense_scenes(gc, contract, golden):
    """(scene, dense sensor-frame cloud, exact 96-point cast) on three flights, the robot in golden poses ascending
    and turned round (descending view)."""
    rng = np.random.default_rng(0)
    lidar = contract["lidar"]
    mount_p, mount_r = np.asarray(lidar["mount"]["position_m"]), np.asarray(lidar["mount"]["rotation_sensor_to_base"])
    for height in (0.05, 0.12, 0.20):
        scene = gc.build_scene(GO2_XML, contract, gc.Staircase(height, 0.3, 8, 4.0, -1.2, -4.0, 4.0))
        for t, turned in ((0, False), (100, False), (200, False), (299, False), (250, True)):
            q = golden["qpos"][t].copy()
            if turned:  # on the upper platform facing down the flight
                q[0], q[2], q[3:7] = 2.0, 8 * height + 0.3, [0.0, 0.0, 0.0, 1.0]
            scene.data.qpos[:] = q
            mujoco.mj_forward(scene.model, scene.data)
            exact = gc.lidar_cloud(scene, contract)
            dirs = gc._random_mid360_rays(rng, 200_000)  # one second of a Mid-360 (200 000 points/s)
            pos, rot = gc.base_pose(scene)
            dist = gc.cast_rays(scene, pos + rot @ mount_p, dirs @ (rot @ mount_r).T, lidar["max_range_m"])
            yield dirs[dist >= 0] * dist[dist >= 0, None], exact


def test_a_dense_cloud_resampled_lands_within_2cm_of_the_exact_cast(exported, gc):
    out, c = exported
    golden = np.load(out / "golden.npz")
    errors = []
    for cloud, exact in _dense_scenes(gc, c, golden):
        points, _ = cloud_adapter.policy_points(cloud, c)
        errors.append(np.linalg.norm(points - exact, axis=1))
    errors = np.concatenate(errors)
    assert len(errors) == 15 * 96 and np.mean(errors <= 0.02) >= 0.95


def test_the_adapter_reports_misses_drops_self_returns_and_refuses_bad_input(exported):
    c = exported[1]
    dirs, pos, rot, max_range = cloud_adapter.contract_lidar(c)
    cloud = np.concatenate([dirs[:10] * 2.0, dirs[10:20] * 0.05, np.full((1, 3), np.nan)])  # 10 hits, 10 too near
    cloud = np.concatenate([cloud, np.ones((len(cloud), 1))], axis=1)  # an intensity column is ignored
    points, hit = cloud_adapter.policy_points(cloud, c)
    assert hit[:10].all() and not hit[10:].any()
    np.testing.assert_allclose(points[:10], pos + 2.0 * dirs[:10] @ rot.T, atol=1e-6)
    np.testing.assert_allclose(points[10:], pos + max_range * dirs[10:] @ rot.T, atol=1e-5)  # the miss value
    with pytest.raises(ValueError, match="x, y, z first"):
        cloud_adapter.policy_points(np.zeros((5, 2)), c)
    with pytest.raises(ValueError, match="no 'lidar' section"):
        cloud_adapter.policy_points(cloud, {**c, "lidar": None})


def test_cli_cloud_turns_a_cloud_file_into_the_policys_points(exported, tmp_path, capsys):
    out, c = exported
    dirs, pos, rot, _ = cloud_adapter.contract_lidar(c)
    np.savetxt(tmp_path / "cloud.csv", dirs * 1.5, delimiter=",")
    assert cli.main(["cloud", "--export", str(out), "--cloud", str(tmp_path / "cloud.csv"),
                     "--out", str(tmp_path / "pts.npy")]) == 0
    assert "96 hits, 0 misses" in capsys.readouterr().out
    np.testing.assert_allclose(np.load(tmp_path / "pts.npy"), pos + 1.5 * dirs @ rot.T, atol=1e-5)
    assert cli.main(["cloud", "--export", str(out), "--cloud", str(tmp_path / "none.npy"),
                     "--out", str(tmp_path / "x.npy")]) == 2
    assert "does not exist" in capsys.readouterr().err
