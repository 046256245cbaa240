"""Behaviour tests for assets/go2/go2.xml: structure against the published facts, standing and a scripted trot."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

GO2_XML = Path(__file__).resolve().parents[1] / "assets" / "go2" / "go2.xml"

LEGS = ("FR", "FL", "RR", "RL")  # Unitree order
PARTS = ("hip", "thigh", "calf")
JOINT_NAMES = [f"{leg}_{part}_joint" for leg in LEGS for part in PARTS]
ACTUATOR_NAMES = [f"{leg}_{part}" for leg in LEGS for part in PARTS]

# Home pose (Isaac Lab Go2 default), per leg (hip, thigh, calf), Unitree order.
HOME_JOINTS = np.array([-0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5])

# From /work/shared/notes/go2-facts.md.
TOTAL_MASS = 15.2064
BODY_MASS = {"base": 6.921, "hip": 0.678, "thigh": 1.152, "calf": 0.241352}
BODY_FACTS = {  # body: (ipos, principal inertia, iquat)
    "base": ((0.021112, 0, -0.005366), (0.107027, 0.0980771, 0.0244531),
             (-0.000543471, 0.713435, -0.00173769, 0.700719)),
    "FL_hip": ((-0.0054, 0.00194, -0.000105), (0.00088403, 0.000596003, 0.000479967),
               (0.497014, 0.499245, 0.505462, 0.498237)),
    "FR_hip": ((-0.0054, -0.00194, -0.000105), (0.00088403, 0.000596003, 0.000479967),
               (0.498237, 0.505462, 0.499245, 0.497014)),
    "RL_hip": ((0.0054, 0.00194, -0.000105), (0.00088403, 0.000596003, 0.000479967),
               (0.505462, 0.498237, 0.497014, 0.499245)),
    "RR_hip": ((0.0054, -0.00194, -0.000105), (0.00088403, 0.000596003, 0.000479967),
               (0.499245, 0.497014, 0.498237, 0.505462)),
    "FL_thigh": ((-0.00374, -0.0223, -0.0327), (0.00594973, 0.00584149, 0.000878787),
                 (0.829533, 0.0847635, -0.0200632, 0.551623)),
    "FR_thigh": ((-0.00374, 0.0223, -0.0327), (0.00594973, 0.00584149, 0.000878787),
                 (0.551623, -0.0200632, 0.0847635, 0.829533)),
    "FL_calf": ((0.00629595, -0.000622121, -0.141417), (0.0014901, 0.00146356, 5.31397e-05),
                (0.710672, 0.00154099, -0.00450087, 0.703508)),
    "FR_calf": ((0.00629595, 0.000622121, -0.141417), (0.0014901, 0.00146356, 5.31397e-05),
                (0.703508, -0.00450087, 0.00154099, 0.710672)),
}
BODY_FACTS["RL_thigh"] = BODY_FACTS["FL_thigh"]
BODY_FACTS["RR_thigh"] = BODY_FACTS["FR_thigh"]
BODY_FACTS["RL_calf"] = BODY_FACTS["FL_calf"]
BODY_FACTS["RR_calf"] = BODY_FACTS["FR_calf"]

HIP_RANGE = (-1.0472, 1.0472)
FRONT_THIGH_RANGE = (-1.5708, 3.4907)
REAR_THIGH_RANGE = (-0.5236, 4.5379)
CALF_RANGE = (-2.7227, -0.83776)
LIDAR_POS = (0.29515, -0.00003, 0.16297)
IMU_POS = (-0.02557, 0, 0.04232)
FOOT_POS = (-0.002, 0, -0.213)


def load_go2() -> mujoco.MjModel:
    """Compile the bare robot (no floor)."""
    return mujoco.MjModel.from_xml_path(str(GO2_XML))


def load_go2_with_floor(friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)) -> mujoco.MjModel:
    """Compile the robot with a terrain-style floor plane (contype 1, conaffinity 2) added through MjSpec."""
    spec = mujoco.MjSpec.from_file(str(GO2_XML))
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
        contype=1, conaffinity=2, friction=list(friction),
    )
    return spec.compile()


def _reset_home(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data


def _roll_pitch(quat: np.ndarray) -> tuple[float, float]:
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return float(roll), float(pitch)


def _same_rotation(q1, q2, atol=1e-5) -> bool:
    q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
    q1, q2 = q1 / np.linalg.norm(q1), q2 / np.linalg.norm(q2)
    return bool(np.allclose(q1, q2, atol=atol) or np.allclose(q1, -q2, atol=atol))


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_go2()


# --------------------------------------------------------------------------- structure


def test_model_compiles_with_expected_dimensions(model):
    assert (model.nq, model.nv, model.nu) == (19, 18, 12)
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.joint(0).name == "root"
    assert model.body(model.jnt_bodyid[0]).name == "base"


def test_options_are_the_chosen_contact_settings(model):
    """The Go2 description's contacts: elliptic cone, impratio 100 (at 1 the feet slip: see the stance-slip test),
    foot spheres condim 6."""
    assert model.opt.timestep == pytest.approx(0.005)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == pytest.approx(100.0)
    feet = [model.geom(f).id for f in ("FR_foot", "FL_foot", "RR_foot", "RL_foot")]
    assert (model.geom_condim[feet] == 6).all()


def test_body_tree_matches_facts(model):
    base = model.body("base").id
    assert model.body_parentid[base] == 0
    for leg in LEGS:
        hip, thigh, calf = (model.body(f"{leg}_{p}").id for p in PARTS)
        assert model.body_parentid[hip] == base
        assert model.body_parentid[thigh] == hip
        assert model.body_parentid[calf] == thigh
        sx = 1 if leg[0] == "F" else -1
        sy = 1 if leg[1] == "L" else -1
        np.testing.assert_allclose(model.body_pos[hip], [sx * 0.1934, sy * 0.0465, 0], atol=1e-9)
        np.testing.assert_allclose(model.body_pos[thigh], [0, sy * 0.0955, 0], atol=1e-9)
        np.testing.assert_allclose(model.body_pos[calf], [0, 0, -0.213], atol=1e-9)


def test_joints_are_in_unitree_order_and_actuated_one_to_one(model):
    names = [model.joint(i).name for i in range(1, model.njnt)]
    assert names == JOINT_NAMES
    # qpos[7:] order follows the joints
    assert [model.jnt_qposadr[model.joint(n).id] for n in JOINT_NAMES] == list(range(7, 19))
    assert [model.actuator(i).name for i in range(model.nu)] == ACTUATOR_NAMES
    for i, jname in enumerate(JOINT_NAMES):
        assert model.actuator_trnid[i, 0] == model.joint(jname).id


def test_joint_axes_ranges_and_dynamics(model):
    for leg in LEGS:
        ranges = {"hip": HIP_RANGE, "thigh": FRONT_THIGH_RANGE if leg[0] == "F" else REAR_THIGH_RANGE,
                  "calf": CALF_RANGE}
        for part in PARTS:
            j = model.joint(f"{leg}_{part}_joint")
            assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
            assert bool(model.jnt_limited[j.id])
            np.testing.assert_allclose(j.range, ranges[part], atol=1e-9)
            np.testing.assert_allclose(j.axis, [1, 0, 0] if part == "hip" else [0, 1, 0], atol=1e-12)
            dof = model.jnt_dofadr[j.id]
            assert model.dof_damping[dof] == pytest.approx(2.0)
            assert model.dof_armature[dof] == pytest.approx(0.01)
            assert model.dof_frictionloss[dof] == pytest.approx(0.2)


def test_actuators_are_position_servos_with_motor_torque_limits(model):
    for i, name in enumerate(ACTUATOR_NAMES):
        limit = 45.43 if name.endswith("calf") else 23.7
        assert bool(model.actuator_forcelimited[i])
        np.testing.assert_allclose(model.actuator_forcerange[i], [-limit, limit])
        assert model.actuator_gainprm[i, 0] == pytest.approx(25.0)  # kp
        assert model.actuator_biasprm[i, 1] == pytest.approx(-25.0)
        assert model.actuator_biasprm[i, 2] == pytest.approx(-0.5)  # kv
        # ctrl is the joint-angle target, limited to the joint range
        assert bool(model.actuator_ctrllimited[i])
        jid = model.actuator_trnid[i, 0]
        np.testing.assert_allclose(model.actuator_ctrlrange[i], model.jnt_range[jid])


def test_masses_and_inertias_equal_facts(model):
    assert model.body_subtreemass[model.body("base").id] == pytest.approx(TOTAL_MASS, abs=1e-3)
    assert mujoco.mj_getTotalmass(model) == pytest.approx(TOTAL_MASS, abs=1e-3)
    assert model.body_mass[model.body("base").id] == pytest.approx(BODY_MASS["base"], abs=1e-9)
    for leg in LEGS:
        for part in PARTS:
            assert model.body(f"{leg}_{part}").mass[0] == pytest.approx(BODY_MASS[part], abs=1e-9)
    for name, (ipos, inertia, iquat) in BODY_FACTS.items():
        b = model.body(name)
        np.testing.assert_allclose(b.ipos, ipos, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(b.inertia, inertia, rtol=1e-6, err_msg=name)
        assert _same_rotation(b.iquat, iquat), name


def test_exactly_23_collision_primitives_feet_condim_6_others_frictionless(model):
    colliding = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
    assert len(colliding) == 23
    feet = [g for g in colliding if model.geom_condim[g] == 6]
    assert sorted(model.geom(g).name for g in feet) == sorted(f"{leg}_foot" for leg in LEGS)
    assert all(model.geom_condim[g] == 1 for g in colliding if g not in feet)
    for g in colliding:
        assert model.geom_group[g] == 3
        assert (model.geom_contype[g], model.geom_conaffinity[g]) == (2, 1)
    # robot parts can never collide with each other: (2 & 1) == 0 both ways
    assert all((model.geom_contype[a] & model.geom_conaffinity[b]) == 0 for a in colliding for b in colliding)
    expected = {"base_collision", "head_collision", "head_sphere_collision"} | {
        f"{leg}_{n}" for leg in LEGS
        for n in ("hip_collision", "thigh_collision", "calf_upper_collision", "calf_lower_collision", "foot")}
    assert {model.geom(g).name for g in colliding} == expected


def test_collision_primitives_match_facts_table(model):
    G = mujoco.mjtGeom

    def check(name, gtype, size, pos, quat=(1, 0, 0, 0)):
        g = model.geom(name)
        assert g.type[0] == gtype, name
        n = {G.mjGEOM_SPHERE: 1, G.mjGEOM_CYLINDER: 2, G.mjGEOM_BOX: 3}[gtype]
        np.testing.assert_allclose(g.size[:n], size, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(g.pos, pos, atol=1e-9, err_msg=name)
        assert _same_rotation(g.quat, quat), name

    check("base_collision", G.mjGEOM_BOX, (0.1881, 0.04675, 0.057), (0, 0, 0))
    check("head_collision", G.mjGEOM_CYLINDER, (0.05, 0.045), (0.285, 0, 0.01))
    check("head_sphere_collision", G.mjGEOM_SPHERE, (0.047,), (0.293, 0, -0.06))
    for leg in LEGS:
        sy = 1 if leg[1] == "L" else -1
        check(f"{leg}_hip_collision", G.mjGEOM_CYLINDER, (0.046, 0.02), (0, sy * 0.08, 0), (0.707107, 0.707107, 0, 0))
        check(f"{leg}_thigh_collision", G.mjGEOM_BOX, (0.1065, 0.01225, 0.017), (0, 0, -0.1065),
              (0.707107, 0, 0.707107, 0))
        if leg == "FL":
            check("FL_calf_upper_collision", G.mjGEOM_CYLINDER, (0.012, 0.06), (0.008, 0, -0.06),
                  (0.994493, 0, -0.104807, 0))
        else:
            check(f"{leg}_calf_upper_collision", G.mjGEOM_CYLINDER, (0.013, 0.06), (0.01, 0, -0.06),
                  (0.995004, 0, -0.0998334, 0))
        check(f"{leg}_calf_lower_collision", G.mjGEOM_CYLINDER, (0.011, 0.0325), (0.02, 0, -0.148),
              (0.999688, 0, 0.0249974, 0))
        check(f"{leg}_foot", G.mjGEOM_SPHERE, (0.022,), FOOT_POS)


def test_feet_carry_rubber_contact_parameters(model):
    for leg in LEGS:
        g = model.geom(f"{leg}_foot")
        assert model.body(g.bodyid[0]).name == f"{leg}_calf"
        np.testing.assert_allclose(g.friction, [0.8, 0.02, 0.01])
        np.testing.assert_allclose(g.solimp, [0.015, 1, 0.022, 0.5, 2])
        assert g.priority[0] == 1
        site = model.site(f"{leg}_foot_site")
        assert site.bodyid[0] == g.bodyid[0]
        np.testing.assert_allclose(site.pos, FOOT_POS, atol=1e-12)


def test_visual_geoms_are_massless_and_never_collide(model):
    visual = [g for g in range(model.ngeom) if model.geom_group[g] == 2]
    assert len(visual) >= 20
    for g in visual:
        assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
    assert all(model.geom_group[g] in (2, 3) for g in range(model.ngeom))


def test_imu_and_lidar_sites(model):
    base = model.body("base").id
    imu, lidar = model.site("imu"), model.site("lidar")
    assert imu.bodyid[0] == base and lidar.bodyid[0] == base
    np.testing.assert_allclose(imu.pos, IMU_POS, atol=1e-12)
    np.testing.assert_allclose(lidar.pos, LIDAR_POS, atol=1e-12)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, lidar.quat)
    rot = rot.reshape(3, 3)
    x_axis = rot[:, 0]
    # sensor x points forward and down, 60 deg below the horizon; y stays the trunk's y
    assert x_axis[0] > 0 and x_axis[2] < 0
    assert np.degrees(np.arctan2(-x_axis[2], x_axis[0])) == pytest.approx(60.0, abs=1e-3)
    np.testing.assert_allclose(rot[:, 1], [0, 1, 0], atol=1e-6)


def test_home_keyframe(model):
    key = model.key("home")
    np.testing.assert_allclose(key.qpos[:7], [0, 0, 0.32, 1, 0, 0, 0])
    np.testing.assert_allclose(key.qpos[7:], HOME_JOINTS)
    np.testing.assert_allclose(key.ctrl, HOME_JOINTS)


# --------------------------------------------------------------------------- dynamics


def _foot_ids(model) -> set[int]:
    return {model.geom(f"{leg}_foot").id for leg in LEGS}


def _min_foot_contact_dist(model, data, feet: set[int]) -> float:
    dists = [data.contact[k].dist for k in range(data.ncon)
             if data.contact[k].geom1 in feet or data.contact[k].geom2 in feet]
    return min(dists, default=0.0)


def test_stands_at_home_pose_on_flat_floor():
    model = load_go2_with_floor()
    data = _reset_home(model)
    xy0 = data.qpos[:2].copy()
    heights, tilts = [], []
    for _ in range(int(3.0 / model.opt.timestep)):
        data.ctrl[:] = HOME_JOINTS
        mujoco.mj_step(model, data)
        assert np.all(np.isfinite(data.qpos)), f"NaN at t={data.time:.3f}"
        heights.append(data.qpos[2])
        tilts.append(max(abs(a) for a in _roll_pitch(data.qpos[3:7])))
    heights = np.array(heights)
    assert heights.min() > 0.22 and heights.max() < 0.36, (heights.min(), heights.max())
    assert np.degrees(max(tilts)) < 10.0
    assert np.linalg.norm(data.qpos[:2] - xy0) < 0.05
    # it settles: the last second is nearly still
    assert np.ptp(heights[-200:]) < 0.005
    assert data.ncon >= 4


def test_scripted_trot_in_place_neither_sinks_slides_nor_falls():
    model = load_go2_with_floor()
    data = _reset_home(model)
    feet = _foot_ids(model)
    dt = model.opt.timestep
    for _ in range(int(1.0 / dt)):  # settle on the floor first
        data.ctrl[:] = HOME_JOINTS
        mujoco.mj_step(model, data)
    xy0, t0 = data.qpos[:2].copy(), data.time
    amp, freq = 0.3, 2.0  # rad on the calf, Hz
    pair_sign = np.array([1.0, -1.0, -1.0, 1.0])  # FR+RL vs FL+RR
    min_height, min_dist, min_up = np.inf, 0.0, 1.0
    for _ in range(int(4.0 / dt)):
        s = np.sin(2 * np.pi * freq * (data.time - t0)) * pair_sign
        target = HOME_JOINTS.copy().reshape(4, 3)
        target[:, 1] += 0.5 * amp * s  # thigh swings forward while ...
        target[:, 2] -= amp * s  # ... the knee folds (lift); the other pair pushes
        data.ctrl[:] = target.ravel()
        mujoco.mj_step(model, data)
        assert np.all(np.isfinite(data.qpos)), f"NaN at t={data.time:.3f}"
        min_height = min(min_height, data.qpos[2])
        min_dist = min(min_dist, _min_foot_contact_dist(model, data, feet))
        min_up = min(min_up, data.xmat[model.body("base").id][8])  # z of the trunk's up-vector
    drift = np.linalg.norm(data.qpos[:2] - xy0)
    assert min_height > 0.18, min_height
    # The foot's soft "rubber" solimp (width 22 mm, as the description) lets a trotting foot sink up to about 16 mm.
    assert min_dist > -0.020, f"foot penetration {min_dist * 1000:.1f} mm"
    assert drift < 0.4, drift  # an open-loop trot walks off a little: 0.31 m in this run with the description's contacts
    assert min_up > 0.8, min_up


def test_stance_slip_is_small_with_the_shipped_contacts_and_large_at_impratio_1():
    """The default contacts (the description's) hold a loaded foot; at impratio 1 the soft feet creep in stance."""
    from workbench.config import EnvCfg
    from workbench.sim.slip import stance_slip

    shipped = EnvCfg()
    shipped.sim.num_threads = 1
    old = EnvCfg()
    old.sim.num_threads = 1
    old.sim.contact_impratio = 1.0
    for task, height in (("flat", 0.0), ("stair-ascend", 0.10)):
        ours = stance_slip(shipped, task, height, seconds=2.5, num_envs=8)
        before = stance_slip(old, task, height, seconds=2.5, num_envs=8)
        assert ours.speeds_mps.size > 500 and before.speeds_mps.size > 500  # the trot loads the feet
        assert ours.median_mps < 0.6 * before.median_mps, (task, ours.median_mps, before.median_mps)
        assert ours.median_mps < 0.10


def test_contact_overrides_reach_the_compiled_model_and_bad_values_are_refused():
    import mujoco

    from workbench.config import EnvCfg
    from workbench.sim.model import compile_model
    from workbench.terrain.stairs import make_stairs

    cfg = EnvCfg()
    geom = make_stairs(cfg.stairs, "stair-ascend", 0.1, np.random.default_rng(0))
    model, idx = compile_model(cfg, geom)
    assert cfg.sim.contacts == "description"
    assert model.opt.impratio == 100 and model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert (model.geom_condim[idx.foot_geom_ids] == 6).all()
    cfg.sim.contacts = "pyramidal"
    model, idx = compile_model(cfg, geom)
    assert model.opt.impratio == 100 and model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert (model.geom_condim[idx.foot_geom_ids] == 3).all()
    cfg.sim.contact_cone, cfg.sim.contact_impratio, cfg.sim.foot_condim = "elliptic", 10.0, 4  # on top of the name
    model, idx = compile_model(cfg, geom)
    assert model.opt.impratio == 10 and model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert (model.geom_condim[idx.foot_geom_ids] == 4).all()
    for field, bad in (("contacts", "sticky"), ("contact_cone", "round"), ("contact_impratio", 0.5),
                       ("foot_condim", 5)):
        cfg = EnvCfg()
        setattr(cfg.sim, field, bad)
        with pytest.raises(ValueError, match=field):
            compile_model(cfg, geom)


def test_stair_tiles_get_commands_of_at_least_the_stair_minimum():
    from workbench.config import EnvCfg
    from workbench.sim.env import Go2StairsEnv
    from workbench.terrain.stairs import make_stairs

    cfg = EnvCfg(num_envs=8)
    cfg.sim.num_threads = 1
    cfg.command.vx_min_mps, cfg.command.vx_max_mps = 0.0, 0.8
    rng = np.random.default_rng(0)

    def tiles(env, ids):
        return [(make_stairs(cfg.stairs, "flat" if i % 2 else "stair-ascend", 0.1, rng), "x") for i in ids]

    env = Go2StairsEnv(cfg, tile_sampler=tiles)
    stairs = env.task != "flat"
    assert stairs.any() and (~stairs).any()
    assert (env.cmd_vx[stairs] >= 0.5).all() and (env.cmd_vx[stairs] <= 0.8).all()
    assert env.cmd_vx[~stairs].min() < 0.5  # flat tiles keep the whole range (8 draws in [0, 0.8])
    cfg.command.fixed_vx_mps = 0.3  # evaluation's fixed command is never raised
    env = Go2StairsEnv(cfg, tile_sampler=tiles)
    assert (env.cmd_vx == 0.3).all()


def test_a_config_from_another_checkout_uses_this_checkouts_robot_description():
    import dataclasses

    from workbench.config import GO2_XML, EnvCfg, env_cfg_from_dict

    data = dataclasses.asdict(EnvCfg())
    data["sim"]["xml_path"] = "/elsewhere/clone/assets/go2/go2.xml"
    assert env_cfg_from_dict(data).sim.xml_path == str(GO2_XML)
    data["sim"]["xml_path"] = "/elsewhere/my_robot.xml"  # a different description is kept (and reported if missing)
    assert env_cfg_from_dict(data).sim.xml_path == "/elsewhere/my_robot.xml"
