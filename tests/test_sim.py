"""Simulation core: terrain, env contract, outcomes, LiDAR, blind region, bad input, rendering."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from workbench.config import DIFFICULTY_GROUPS, EnvCfg, LidarCfg, StairsCfg
from workbench.sensors import lidar
from workbench.mdp.observations import DEFAULT_OBS_DIMS as OBS_DIMS
from workbench.sim.env import Go2StairsEnv
from workbench.sim.model import AssetError, compile_model
from workbench.terrain.stairs import TerrainError, height_at, make_stairs, next_step_features
from workbench.utils.rotations import quat_to_mat, rot_y

torch.set_num_threads(1)


def small_env(n: int = 2, task: str = "stair-ascend", difficulty: str = "medium", **kw) -> Go2StairsEnv:
    cfg = EnvCfg(num_envs=n, task=task, difficulty=difficulty, **kw)
    cfg.sim.num_threads = 1
    return Go2StairsEnv(cfg)


def fixed_height_env(h: float, task: str = "stair-ascend", n: int = 1) -> Go2StairsEnv:
    cfg = EnvCfg(num_envs=n, task=task)
    cfg.sim.num_threads = 1
    return Go2StairsEnv(cfg, tile_sampler=lambda env, ids: [(make_stairs(cfg.stairs, task, h, env.rng), "x")
                                                            for _ in ids])


# --- terrain ------------------------------------------------------------------------------------------


def test_terrain_is_reproducible_from_the_generator():
    cfg = StairsCfg()
    a = [make_stairs(cfg, "stair-ascend", "hard", np.random.default_rng(7)) for _ in range(3)]
    b = make_stairs(cfg, "stair-ascend", "hard", np.random.default_rng(8))
    assert a[0] == a[1] == a[2]
    assert a[0] != b


@pytest.mark.parametrize("group", ["tiny", "medium", "hard"])
def test_difficulty_groups_sample_inside_the_papers_ranges(group):
    lo, hi = DIFFICULTY_GROUPS[group]
    rng = np.random.default_rng(0)
    h = np.array([make_stairs(StairsCfg(), "stair-ascend", group, rng).step_height_m for _ in range(300)])
    assert h.min() >= lo and h.max() <= hi
    assert h.max() - h.min() > 0.6 * (hi - lo)  # the whole range is used, not one value


def test_flat_group_has_no_steps():
    g = make_stairs(StairsCfg(), "stair-ascend", "flat", np.random.default_rng(0))
    assert g.task == "flat" and g.total_height_m == 0.0
    assert np.all(height_at(g, np.linspace(-4, 4, 50), np.zeros(50)) == 0.0)


def test_height_function_is_a_staircase():
    g = make_stairs(StairsCfg(num_steps=5, tread_m=0.3), "stair-ascend", 0.1, np.random.default_rng(0))
    x0 = g.stairs_start_x_m
    xs = np.array([x0 - 0.1, x0 + 0.05, x0 + 0.35, x0 + 1.45, x0 + 3.0])
    np.testing.assert_allclose(height_at(g, xs, np.zeros(5)), [0.0, 0.1, 0.2, 0.5, 0.5])
    f = next_step_features(g, np.array([x0 - 0.2, x0 + 0.1]), np.array([1.0, -1.0]))
    np.testing.assert_allclose(f["dist_to_edge_m"], [0.2, 0.1])
    np.testing.assert_allclose(f["next_step_height_m"], [0.1, -0.1])


@pytest.mark.parametrize("kwargs, name", [
    (dict(difficulty=-0.05), "step_height_m"),
    (dict(difficulty=0.5), "step_height_m"),
    (dict(difficulty=0.1, num_steps=0), "num_steps"),
    (dict(difficulty=0.1, tread_m=0.05), "tread_m"),
    (dict(difficulty=0.1, num_steps=16, tread_m=0.6), "num_steps"),
])
def test_out_of_range_terrain_names_the_parameter_and_range(kwargs, name):
    difficulty = kwargs.pop("difficulty")
    with pytest.raises(TerrainError, match=name) as e:
        make_stairs(StairsCfg(), "stair-ascend", difficulty, np.random.default_rng(0), **kwargs)
    assert "[" in str(e.value)  # the allowed range is stated


def test_missing_or_broken_asset_gives_a_clear_error(tmp_path):
    cfg = EnvCfg()
    geom = make_stairs(cfg.stairs, "flat", "flat", np.random.default_rng(0))
    cfg.sim.xml_path = str(tmp_path / "nope.xml")
    with pytest.raises(AssetError, match="not found"):
        compile_model(cfg, geom)
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom type='sphere'/></worldbody></mujoco>")
    cfg.sim.xml_path = str(bad)
    with pytest.raises(AssetError, match="bad.xml"):
        compile_model(cfg, geom)


# --- env contract --------------------------------------------------------------------------------------


def test_vecenv_shapes_dtypes_and_groups():
    env = small_env(3)
    obs = env.get_observations()
    assert obs.batch_size == torch.Size([3])
    for k, d in OBS_DIMS.items():
        assert obs[k].shape == (3, d) and obs[k].dtype == torch.float32
    obs, rew, done, extras = env.step(torch.zeros(3, 12))
    assert rew.shape == (3,) and rew.dtype == torch.float32
    assert done.shape == (3,) and done.dtype == torch.bool
    assert extras["time_outs"].shape == (3,)
    assert env.num_actions == 12 and env.max_episode_length == 1000


def test_robot_stands_with_zero_actions():
    env = small_env(2, task="flat", difficulty="flat")
    for _ in range(100):  # 2 s
        _, _, done, _ = env.step(torch.zeros(2, 12))
        assert not done.any()
    s = env.last_state
    assert np.all(s.base_height_m > 0.2) and np.all(s.gravity_b[:, 2] < -0.97)


def test_fall_terminates_and_auto_resets():
    env = small_env(2, task="flat", difficulty="flat")
    env.step(torch.zeros(2, 12))
    env.teleport(0, np.array([0.0, 0.0, 0.08]), yaw=0.0)  # base on the ground
    _, _, done, extras = env.step(torch.zeros(2, 12))
    assert done.tolist() == [True, False]
    out = extras["outcomes"]
    assert out.fell[0] and not out.success[0]
    assert out.fall_cause[0] in ("base contact", "base too low"), out.fall_cause  # the trunk on the floor
    assert env.episode_length_buf[0] == 0 and env.episode_length_buf[1] == 2
    assert env.get_observations()["proprio"][0, 5] < -0.99  # reset upright: gravity along -z


def test_ascend_success_when_base_reaches_the_top_edge():
    env = fixed_height_env(0.12)
    geom = env.tiles[0]
    top = geom.total_height_m
    env.step(torch.zeros(1, 12))
    env.teleport(0, np.array([geom.tile_length_m / 2 + 0.02, 0.0, top + 0.3]), yaw=0.0)
    _, _, done, extras = env.step(torch.zeros(1, 12))
    out = extras["outcomes"]
    assert done[0] and out.reached_tile_edge[0] and out.progress_ok[0]
    assert out.delta_z_m[0] >= out.h_target_m[0] > 0 and out.success[0]


def test_fall_on_the_stairs_is_not_a_success():
    env = fixed_height_env(0.12)
    geom = env.tiles[0]
    env.step(torch.zeros(1, 12))
    env.teleport(0, np.array([geom.stairs_end_x_m + 0.5, 0.0, geom.total_height_m + 0.06]), yaw=0.0)
    _, _, done, extras = env.step(torch.zeros(1, 12))
    assert done[0] and extras["outcomes"].fell[0] and not extras["outcomes"].success[0]


def test_descend_success_requires_going_down():
    env = fixed_height_env(0.10, task="stair-descend")
    geom = env.tiles[0]
    env.step(torch.zeros(1, 12))
    env.teleport(0, np.array([-geom.tile_length_m / 2 - 0.02, 0.0, 0.3]), yaw=np.pi)
    _, _, _, extras = env.step(torch.zeros(1, 12))
    out = extras["outcomes"]
    assert out.task[0] == "stair-descend" and out.delta_z_m[0] <= -out.h_target_m[0] and out.success[0]


def test_robot_stands_on_a_platform_taller_than_the_compiled_tile():
    env = fixed_height_env(0.20, task="stair-descend", n=2)  # platform 1.6 m, compiled tile top 0.8 m
    for _ in range(50):
        _, _, done, _ = env.step(torch.zeros(2, 12))
        assert not done.any()
    assert np.all(env.last_state.base_height_m > 0.2)


def test_unstable_env_is_reset_and_counted_without_poisoning_the_batch():
    env = small_env(3, task="flat", difficulty="flat")
    env.step(torch.zeros(3, 12))
    env._qvel[1, :] = np.nan
    obs, rew, done, _ = env.step(torch.zeros(3, 12))
    assert done.tolist() == [False, True, False]
    assert env.num_unstable == 1
    assert torch.isfinite(rew).all() and all(torch.isfinite(v).all() for v in obs.values())
    for _ in range(5):
        obs, rew, done, _ = env.step(torch.zeros(3, 12))
    assert not done.any()


def _stood_at_the_flight(reward) -> tuple:
    """Two envs at the foot of a 22 cm flight with ``reward``, 30 zero-action steps in: (env, last snapshot)."""
    env = fixed_height_env(0.22, n=2)
    env.cfg.reward = reward
    env.reset()
    for _ in range(30):
        env.step(torch.zeros(2, 12))
    return env, env.last_state


def _heading_xy(d, env) -> np.ndarray:
    """The base's forward axis in the ground plane (unit), from MuJoCo's own body pose."""
    fwd = d.xmat[env.idx.base_body_id].reshape(3, 3)[:, 0]
    return fwd[:2] / np.linalg.norm(fwd[:2])


def test_body_clearance_is_each_trunk_corner_and_the_head_above_the_terrain_under_it():
    """With ``reward.body_clearance`` on, the snapshot's clearances match MuJoCo's own poses (geom_xpos, geom_xmat) of
    the trunk box's bottom corners and the head sphere's bottom, minus the tile's height there (for the head, the
    higher under its centre and its front); off, the snapshot leaves them out."""
    import mujoco

    from workbench.config import RewardCfg

    env, s = _stood_at_the_flight(RewardCfg(body_clearance=-5.0))
    gid = lambda n: mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    trunk, head = gid("base_collision"), gid("head_sphere_collision")
    sx, sy, sz = env.model.geom_size[trunk]
    r = env.model.geom_size[head, 0]
    for i in range(2):
        d = env.batch.get_data(i)
        corners = d.geom_xpos[trunk] + np.array([[sx, -sy, -sz], [sx, sy, -sz], [-sx, -sy, -sz], [-sx, sy, -sz]]) @ \
            d.geom_xmat[trunk].reshape(3, 3).T
        want = corners[:, 2] - height_at(env.tiles[i], corners[:, 0], corners[:, 1])
        c = d.geom_xpos[head]
        fwd = _heading_xy(d, env)
        ground = max(height_at(env.tiles[i], c[:1], c[1:2])[0],
                     height_at(env.tiles[i], c[:1] + r * fwd[0], c[1:2] + r * fwd[1])[0])
        np.testing.assert_allclose(s.body_clearance_m[i], np.append(want, c[2] - r - ground), atol=1e-9)
    assert np.all(s.body_clearance_m[:, :4] > 0.15), "a Go2 standing at the foot of the flight holds its trunk up"
    cfg = EnvCfg(num_envs=1, task="stair-ascend", difficulty="medium")
    cfg.sim.num_threads, cfg.reward.body_clearance = 1, 0.0
    off = Go2StairsEnv(cfg)
    off.step(torch.zeros(1, 12))
    assert off.last_state.body_clearance_m is None


def test_terrain_pitch_is_a_line_fitted_to_the_tile_along_the_base_track():
    """With ``reward.pitch_to_slope`` on (beside both clearance terms, which share the height lookup), the snapshot's
    terrain pitch is the slope of a least-squares line through the tile's heights along the base's heading, and the
    clearances are what they are without it; off, the snapshot leaves it out."""
    from workbench.config import RewardCfg

    both = dict(body_clearance=-5.0, knee_clearance=-20.0)
    env, s = _stood_at_the_flight(RewardCfg(pitch_to_slope=-10.0, **both))
    _, plain = _stood_at_the_flight(RewardCfg(pitch_to_slope=0.0, **both))
    track = np.linspace(-0.3, 0.45, 6)
    for i in range(2):
        d = env.batch.get_data(i)
        p, fwd = d.xpos[env.idx.base_body_id], _heading_xy(d, env)
        z = height_at(env.tiles[i], p[0] + track * fwd[0], p[1] + track * fwd[1])
        np.testing.assert_allclose(s.terrain_pitch_rad[i], np.arctan(np.polyfit(track, z, 1)[0]), atol=1e-9)
    assert np.all(s.terrain_pitch_rad == 0.0), "spawned on the flat approach, the track is flat"
    np.testing.assert_allclose(s.body_clearance_m, plain.body_clearance_m, atol=1e-9)
    np.testing.assert_allclose(s.knee_clearance_m, plain.knee_clearance_m, atol=1e-9)
    assert plain.terrain_pitch_rad is None


def test_the_fitted_pitch_of_a_flight_is_its_slope_whatever_the_phase():
    """On a 22 cm x 0.30 m flight (36.3 degrees) the line through six points 0.15 m apart gives the flight's slope
    within a few degrees wherever the track starts on it, and 0 on flat ground."""
    from workbench.sim.env import fitted_pitch

    track = np.linspace(-0.3, 0.45, 6)
    starts = np.linspace(1.0, 1.3, 31)[:, None]  # one tread of phases, on the flight
    stairs = 0.22 * np.floor((starts + track) / 0.30)
    got = np.degrees(fitted_pitch(track, stairs))
    assert np.all(np.abs(got - np.degrees(np.arctan(0.22 / 0.30))) < 5.0), got
    assert np.all(fitted_pitch(track, np.zeros((2, 6))) == 0.0)


def test_knee_clearance_is_each_knee_above_the_highest_terrain_of_its_footprint():
    """With ``reward.knee_clearance`` on (beside ``body_clearance``, which shares the height lookup), each knee's
    clearance is MuJoCo's own calf-body origin (xpos) less the thigh box's half-thickness and the highest tile height
    at it and ``knee_footprint_m`` ahead of and behind it along the heading; off, the snapshot leaves it out."""
    import mujoco

    from workbench.config import RewardCfg

    env, s = _stood_at_the_flight(RewardCfg(body_clearance=-5.0, knee_clearance=-20.0, knee_footprint_m=0.05))
    calves = [mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_calf") for leg in ("FR", "FL", "RR", "RL")]
    thigh = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, "FR_thigh_collision")
    half = env.model.geom_size[thigh, 2]
    for i in range(2):
        d = env.batch.get_data(i)
        fwd = _heading_xy(d, env)
        want = []
        for b in calves:
            k = d.xpos[b]
            ground = max(height_at(env.tiles[i], k[:1] + t * fwd[0], k[1:2] + t * fwd[1])[0] for t in (0.0, 0.05, -0.05))
            want.append(k[2] - half - ground)
        np.testing.assert_allclose(s.knee_clearance_m[i], want, atol=1e-6)
    assert np.all(s.knee_clearance_m > 0.08), "a Go2 standing at the foot of the flight holds its knees up"
    assert s.body_clearance_m is not None and np.all(s.body_clearance_m[:, :4] > 0.15)
    off = small_env(1)
    off.step(torch.zeros(1, 12))
    assert off.last_state.knee_clearance_m is None


def test_a_contact_mix_steps_each_env_as_a_model_compiled_with_its_drawn_setting():
    """``RandomizationCfg.contact_models``: an env drawing only 'pyramidal' on top of the description's model steps
    exactly as a model compiled with the pyramidal cone; a two-model mix gives envs both, each simulation's cone,
    impratio and foot condim those of the name ``ContactMix.current`` reads back; a reset draws again."""
    from workbench.config import CONTACT_SETTINGS, RandomizationCfg, SimCfg
    from workbench.sim.model import CONES

    plain = small_env(2, sim=SimCfg(contacts="pyramidal", num_threads=1))
    drawn = small_env(2, sim=SimCfg(contacts="description", num_threads=1),
                      randomization=RandomizationCfg(contact_models=("pyramidal",)))
    described = small_env(2, sim=SimCfg(contacts="description", num_threads=1))
    assert drawn._contact_mix.current() == ["pyramidal"] * 2 and plain._contact_mix is None
    for _ in range(40):
        for env in (plain, drawn, described):
            env.step(torch.zeros(2, 12))
    q = [np.array([e.batch.get_data(i).qpos for i in range(2)]) for e in (plain, drawn, described)]
    np.testing.assert_array_equal(q[1], q[0])
    assert np.abs(q[2] - q[0]).max() > 1e-3, "the description's contacts step differently"

    mixed = small_env(16, sim=SimCfg(contacts="description", num_threads=1),
                      randomization=RandomizationCfg(contact_models=("description", "pyramidal")))
    names = mixed._contact_mix.current()
    assert set(names) == {"description", "pyramidal"}
    cone, impratio = mixed.batch.expanded("opt.cone"), mixed.batch.expanded("opt.impratio")
    condim = mixed.batch.expanded("geom_condim")[:, mixed.idx.foot_geom_ids]
    for i, name in enumerate(names):
        want = CONTACT_SETTINGS[name]
        assert cone[i] == int(CONES[want["cone"]]) and impratio[i] == want["impratio"]
        assert (condim[i] == want["foot_condim"]).all()
    mixed.reset()
    assert mixed._contact_mix.current() != names, "each reset draws again"
    weighted = small_env(16, sim=SimCfg(contacts="description", num_threads=1), randomization=RandomizationCfg(
        contact_models=("description", "description", "description", "pyramidal")))
    drawn_names = []
    for _ in range(25):
        weighted.reset()
        drawn_names += weighted._contact_mix.current()
    share = drawn_names.count("pyramidal") / len(drawn_names)  # 400 draws: 0.25 +- 0.022
    assert 0.16 < share < 0.34, f"a name listed once of four is drawn a quarter of the time, got {share:.2f}"
    with pytest.raises(ValueError, match="sim.contacts must be one of"):
        small_env(2, randomization=RandomizationCfg(contact_models=("rubber",)))


def test_randomisation_gives_each_env_its_own_friction_and_mass_and_noise_changes_obs():
    from workbench.config import ObsCfg, RandomizationCfg

    env = small_env(4, task="flat", difficulty="flat", randomization=RandomizationCfg(enabled=True))
    foot = env.idx.foot_geom_ids[0]
    fr = env.batch.expanded("geom_friction")[:, foot, 0]
    mass = env.batch.expanded("body_mass")[:, env.idx.base_body_id]
    assert len(set(np.round(fr, 6))) == 4 and np.all((fr >= 0.5) & (fr <= 1.25))
    assert len(set(np.round(mass, 6))) == 4 and np.all(mass >= env._base_mass0 - 1.0)
    for _ in range(10):
        _, _, done, _ = env.step(torch.zeros(4, 12))
        assert not done.any()
    quiet, noisy = small_env(1, task="flat", difficulty="flat"), small_env(1, task="flat", difficulty="flat",
                                                                           obs=ObsCfg(noise=True))
    a, b = quiet.get_observations()["proprio"], noisy.get_observations()["proprio"]
    assert not torch.allclose(a, b) and torch.allclose(a[:, 6:9], b[:, 6:9])  # the command is never noised


def test_mask_zeroes_only_the_policy_cloud():
    env = small_env(2)
    env.set_mask_pc(True)
    obs = env.get_observations()
    assert torch.all(obs["policy_pc"] == 0) and torch.any(obs["pointcloud"] != 0)
    env.set_mask_pc(False)
    assert torch.any(env.get_observations()["policy_pc"] != 0)


def test_live_stair_edit_changes_what_the_lidar_sees():
    env = fixed_height_env(0.05)
    z_low = env.last_scan.points_world[0, env.last_scan.hit[0], 2].max()
    geom = make_stairs(env.cfg.stairs, "stair-ascend", 0.20, env.rng)
    env.set_tiles(np.array([0]), [(geom, "x")])
    env.step(torch.zeros(1, 12))
    z_high = env.last_scan.points_world[0, env.last_scan.hit[0], 2].max()
    assert z_high > z_low + 0.1


# --- sensors -------------------------------------------------------------------------------------------


def _march(geom, origin, direction, max_range, step=1e-4):
    """Reference ray-terrain intersection by marching the closed-form height function."""
    t = np.arange(0, max_range, step)
    p = origin + t[:, None] * direction
    below = p[:, 2] <= height_at(geom, p[:, 0], p[:, 1])
    return p[np.argmax(below)] if below.any() else None


def test_lidar_hits_land_where_a_hand_computed_ray_meets_the_stairs():
    env = fixed_height_env(0.15)
    scan, geom = env.last_scan, env.tiles[0]
    on_steps = 0
    for r in range(0, lidar.ray_pattern(env.cfg.lidar).shape[0], 7):
        expected = _march(geom, scan.origin_world[0], scan.dirs_world[0, r], env.cfg.lidar.max_range_m)
        if expected is None:
            assert not scan.hit[0, r]
            continue
        assert scan.hit[0, r]
        np.testing.assert_allclose(scan.points_world[0, r], expected, atol=2e-3)
        on_steps += expected[2] > 0.01
    assert on_steps >= 2  # some of the checked rays really land on the steps


@pytest.mark.parametrize("task", ["stair-ascend", "stair-descend", "flat"])
@pytest.mark.parametrize("stair_width", [4.0, 1.2])
def test_closed_form_stair_rays_match_mujoco_ray_casting(task, stair_width):
    """The default caster's distances equal MuJoCo's ray-box tests for rays in every direction."""
    import mujoco.batch

    from workbench.sensors.stair_rays import cast_stairs, inside_strip

    rng = np.random.default_rng(7)
    cfg = EnvCfg()
    cfg.stairs.stair_width_m = stair_width
    geom = make_stairs(cfg.stairs, task, 0.17, rng)
    model, _ = compile_model(cfg, geom)
    batch = mujoco.batch.Batch(model, nsim=6, nthread=1, persistent=True)
    batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    batch.bind("qpos")[:, 2] = -50.0  # the robot out of the way (rays ignore it anyway)
    batch.forward()
    n, r = 6, 400
    origin = np.stack([rng.uniform(-4.0, 4.0, n), rng.uniform(-0.45, 0.45, n) * stair_width, np.zeros(n)], 1)
    origin[:, 2] = height_at(geom, origin[:, 0], origin[:, 1]) + rng.uniform(0.05, 0.6, n)
    dirs = rng.normal(size=(n, r, 3))
    dirs[..., 2] -= 0.5
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    expected, _ = batch.ray(np.broadcast_to(origin[:, None], dirs.shape).copy(), dirs,
                            geomgroup=lidar.TERRAIN_GEOMGROUP)
    full = lambda v: np.full(n, float(v))  # noqa: E731
    h = 0.0 if task == "flat" else geom.step_height_m
    with np.errstate(all="ignore"):
        got = cast_stairs(origin, dirs, full(h), full(geom.tread_m), full(geom.num_steps), full(geom.stairs_start_x_m),
                          full(stair_width / 2), full(geom.platform_end_x_m))
    assert inside_strip(origin, full(stair_width / 2), full(geom.platform_end_x_m)).all()
    hits = expected >= 0
    assert 0.3 < hits.mean() < 1.0  # both hits and misses are exercised
    np.testing.assert_array_equal(got >= 0, hits)
    np.testing.assert_allclose(got[hits], expected[hits], atol=1e-9)


def test_both_casters_give_the_same_cloud_and_off_strip_origins_fall_back():
    clouds = {}
    for caster in ("stairs", "mujoco"):
        env = fixed_height_env(0.12, n=2)
        env.cfg.lidar.caster = caster
        for _ in range(5):
            obs, *_ = env.step(torch.zeros(2, 12))
        clouds[caster] = obs["pointcloud"]
    torch.testing.assert_close(clouds["stairs"], clouds["mujoco"], atol=1e-6, rtol=0)
    # A robot beside narrow stairs: the closed form does not apply, MuJoCo's caster answers instead.
    cfg = EnvCfg(num_envs=1, task="stair-ascend")
    cfg.sim.num_threads = 1
    cfg.stairs.stair_width_m = 0.6
    env = Go2StairsEnv(cfg, tile_sampler=lambda env, ids: [(make_stairs(cfg.stairs, "stair-ascend", 0.15, env.rng),
                                                            "x") for _ in ids])
    env.teleport(0, np.array([-1.5, 1.0, 0.32]), yaw=-1.2)  # left of the stairs, looking at their side
    env._observe()
    scan = env.last_scan
    from workbench.sensors.stair_rays import inside_strip

    assert not inside_strip(scan.origin_world, env._tile_arrays["hw"], env._tile_arrays["xend"]).any()
    ref = lidar.cast(env.batch, dataclasses.replace(env.cfg.lidar, caster="mujoco"), env.lidar_pattern,
                     scan.origin_world, env.last_sensor_rot, env._qpos[:, 0:3], quat_to_mat(env._qpos[:, 3:7]))
    np.testing.assert_allclose(scan.dist_m, ref.dist_m, atol=1e-9)
    assert (scan.points_world[0, scan.hit[0], 2] > 0.01).any()  # it sees the side of the stairs


def test_unknown_caster_is_rejected():
    cfg = EnvCfg(num_envs=1)
    cfg.lidar.caster = "raytrace"
    with pytest.raises(ValueError, match="caster"):
        Go2StairsEnv(cfg)


def test_cloud_is_in_the_base_frame_and_misses_report_max_range():
    env = small_env(1, task="flat", difficulty="flat")
    scan = env.last_scan
    s_rot = env.last_sensor_rot[0]
    # A ray pointing far above the horizon must miss and report max range.
    up = np.array([[0.0, 0.0, 1.0]])
    miss = lidar.finish_scan(env.cfg.lidar, scan.origin_world[:1], up[None], np.array([[-1.0]]),
                             env._qpos[:1, 0:3], quat_to_mat(env._qpos[:1, 3:7]))
    assert not miss.hit[0, 0] and np.isclose(miss.dist_m[0, 0], env.cfg.lidar.max_range_m)
    base = env._qpos[0, 0:3]
    rot = quat_to_mat(env._qpos[0, 3:7])
    back = base + scan.points_base[0] @ rot.T
    np.testing.assert_allclose(back, scan.points_world[0], atol=1e-6)  # the base-frame cloud is float32
    assert s_rot.shape == (3, 3)


def test_blind_region_grows_when_the_robot_pitches_nose_up():
    cfg = LidarCfg()
    mount_pos = np.array([0.29515, 0.0, 0.16297])
    mount_rot = rot_y(np.deg2rad(60.0))
    xs, ys = np.meshgrid(np.linspace(0.0, 1.4, 15), np.linspace(-0.3, 0.3, 5), indexing="ij")
    ground = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], -1)[None]
    fractions = []
    for pitch_deg in (0.0, -15.0, -30.0):  # negative about +y = nose up, as when climbing
        base_rot = rot_y(np.deg2rad(pitch_deg))[None]
        origin, srot = lidar.sensor_pose(np.array([[0.0, 0.0, 0.30]]), base_rot, mount_pos, mount_rot)
        fractions.append(lidar.outside_fov(cfg, ground, origin, srot).mean())
    assert fractions[0] < fractions[1] < fractions[2]
    frustum = lidar.fov_frustum(cfg, origin[0], srot[0])
    assert frustum.shape[1] == 3 and np.allclose(frustum[0], origin[0])


# --- rendering -----------------------------------------------------------------------------------------


def test_screenshot_shows_robot_steps_and_lidar_markers(tmp_path):
    import cv2

    from workbench.render import screenshot

    out = tmp_path / "shot.png"
    img = screenshot("stair-ascend", 0.15, str(out), steps=5)
    assert out.is_file() and img.shape == (720, 960, 3)
    read = cv2.imread(str(out))[..., ::-1]
    r, g, b = (read[..., i].astype(int) for i in range(3))
    stairs = (r > 150) & (g > 110) & (g < 190) & (b < 130) & (r - b > 60)   # tan step material
    shell = (r > 190) & (g > 190) & (b > 190)                              # white Go2 shell
    markers = (g > 180) & (r < 120) & (b < 140)                            # green LiDAR hits
    assert stairs.mean() > 0.05, stairs.mean()
    assert shell.sum() > 500, shell.sum()
    assert markers.sum() > 300, markers.sum()


def test_observation_widths_follow_the_config_and_the_run_records_them():
    from workbench.mdp.observations import layout_for

    cfg = EnvCfg(num_envs=2)
    cfg.sim.num_threads = 1
    cfg.lidar.num_azimuth, cfg.reference.num_x = 10, 10  # 80 rays, 80 reference points
    env = Go2StairsEnv(cfg)
    obs = env.get_observations()
    assert env.obs_dims == layout_for(cfg).dims
    assert {k: obs[k].shape[1] for k in obs.keys()} == env.obs_dims
    assert env.obs_dims["pointcloud"] == env.obs_dims["reference"] == 240 and env.obs_dims["critic"] == 45 + 3 + 240 + 4
    crit = env.obs_layout.critic
    np.testing.assert_array_equal(obs["critic"][:, crit["proprio"]], obs["proprio"])
    np.testing.assert_array_equal(obs["critic"][:, crit["reference"]], obs["reference"])
    cfg.reference.num_y = 9
    with pytest.raises(ValueError, match="same size"):
        layout_for(cfg)


# --- the driver API -----------------------------------------------------------------------------------


def test_driver_api_sets_the_command_and_reports_the_running_episode():
    env = small_env(2, difficulty="tiny")
    env.set_forward_command(0.7)
    obs = env.get_observations()
    assert (env.forward_command() == 0.7).all()
    assert torch.allclose(obs["proprio"][:, 6], torch.tensor(0.7))  # the command enters the proprio input now
    env.step(torch.zeros(2, 12))
    env.reset()
    assert (env.forward_command() == 0.7).all(), "a fixed command survives resets"
    env.set_command_range(0.2, 0.4)
    assert env.command_range() == (0.2, 0.4)
    for _ in range(3):
        env.step(torch.zeros(2, 12))
    ep = env.episode_state(1)
    assert ep.steps == 3 and ep.time_s == pytest.approx(3 * env.dt) and ep.task == "stair-ascend"
    assert ep.group == "tiny" and ep.tile is env.tiles[1] and ep.command_vx_mps == 0.7
    ep.spawn_pos_w[:] = 99.0
    assert env.episode_state(1).spawn_pos_w[0] != 99.0, "the episode state is a copy"
    with pytest.raises(dataclasses.FrozenInstanceError):
        ep.steps = 0
    pos, quat = env.body_poses(0, np.array([env.idx.base_body_id]))
    assert np.allclose(pos[0], env.base_position(0)) and np.allclose(np.linalg.norm(quat, axis=1), 1.0)
    with pytest.raises(ValueError, match="PC blend"):
        env.set_pc_blend(1.5)
    env.set_pc_blend(0.0)
    env.reset()
    assert torch.equal(env.get_observations()["policy_pc"], env.get_observations()["reference"])
    for _ in range(5):
        env.step(torch.zeros(2, 12))
    q = env.pose(0)
    env.set_pose(1, q, as_spawn=True)  # robot 1 at robot 0's pose, at rest, its progress counted from there
    assert np.array_equal(env.pose(1), q) and env.judge_running(1).progress_m[0] == 0.0
    assert np.allclose(env.base_position(1), q[0:3])
    with pytest.raises(ValueError, match="qpos must have shape"):
        env.set_pose(0, q[:7])
    env.close()
    assert env.closed


def _env_attribute_misuse(tree) -> list[tuple[int, str]]:
    """(line, text) of every read of an env's private attribute and every assignment into an env's attributes or
    config, where an env is a name ending in ``env`` or an ``.env`` / ``._env`` attribute."""
    import ast

    def is_env(node) -> bool:
        name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else ""
        return name == "env" or name.endswith("_env")

    def env_attr(node):
        """The ``<env>.attr`` at the root of an attribute / subscript chain, or None."""
        while isinstance(node, (ast.Attribute, ast.Subscript)):
            if isinstance(node, ast.Attribute) and is_env(node.value):
                return node
            node = node.value
        return None

    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and is_env(node.value) and node.attr.startswith("_"):
            found.append((node.lineno, f"reads .{node.attr}"))
        # The MuJoCo batch is the env's storage, whatever the variable holding the env is called (mujoco.batch,
        # the module, is not).
        if isinstance(node, ast.Attribute) and node.attr == "batch" and not (
                isinstance(node.value, ast.Name) and node.value.id == "mujoco"):
            found.append((node.lineno, "reads .batch"))
        targets = (node.targets if isinstance(node, ast.Assign) else [node.target]
                   if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else [])
        for t in targets:
            for el in (t.elts if isinstance(t, ast.Tuple) else [t]):
                hit = env_attr(el)
                if hit is not None:
                    found.append((el.lineno, f"assigns into .{hit.attr}"))
    return found


def test_the_misuse_check_finds_private_reads_and_assignments():
    import ast

    src = ("env._qpos[0] = 1\nx = self.env._obs\nself.env.cfg.command.fixed_vx_mps = 1\nenv.cmd_vx[:] = 2\n"
           "a, self.env.pc_blend = 1, 2\nenv.ep.length += 1\ny = env.cmd_vx[0]\nenv.set_pc_blend(1)\nself.cfg.a = 1\n"
           "q = src.batch.bind('qpos')\nb = mujoco.batch.Batch\n")
    lines = sorted({line for line, _ in _env_attribute_misuse(ast.parse(src))})
    assert lines == [1, 2, 3, 4, 5, 6, 10]


def test_nothing_outside_sim_reads_env_internals_or_assigns_env_attributes():
    """The driver API (``Go2StairsEnv.set_forward_command``, ``episode_state``, ``body_poses``, ...) is the only way
    in from outside ``workbench/sim/``."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    files = [p for d in ("workbench", "web_panels") for p in sorted((root / d).rglob("*.py"))
             if "sim" not in p.relative_to(root).parts[1:-1]]
    assert len(files) > 30
    bad = [f"{p.relative_to(root)}:{line}: {what}" for p in files
           for line, what in _env_attribute_misuse(ast.parse(p.read_text()))]
    assert not bad, "\n".join(bad)


def test_the_same_seed_and_actions_give_the_same_rollout_falls_and_resets_included():
    """``bench train`` times the bare env by replaying a collection's actions on a second env built with the same
    seed: that env must step through the same states, tiles and resets."""
    cfg = EnvCfg(num_envs=4, difficulty="medium")
    cfg.sim.num_threads = 2
    cfg.sim.episode_length_s = 1.0  # time-outs (and so resets with new tiles) inside the rollout
    a, b = Go2StairsEnv(cfg), Go2StairsEnv(cfg)
    rng = np.random.default_rng(0)
    resets = 0
    try:
        for _ in range(80):
            act = torch.as_tensor(rng.normal(0.0, 2.0, (4, 12)), dtype=torch.float32)  # wild: falls too
            oa, _, da, _ = a.step(act)
            ob, _, db, _ = b.step(act)
            resets += int(da.sum())
            assert torch.equal(da, db)
            for group in ("proprio", "policy_pc", "critic"):
                torch.testing.assert_close(oa[group], ob[group], rtol=0, atol=0)
    finally:
        a.close()
        b.close()
    assert resets >= 4
