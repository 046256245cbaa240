"""Reference client: run an exported Go2 stair policy in MuJoCo from its export folder alone.

It reads only the export folder (``export.json``, the deployment contract, and ``policy.onnx``), loads a Go2 MJCF given
on the command line, builds a staircase, casts the contract's 96 LiDAR rays, runs the ONNX policy at the contract's
rate (50 Hz) and reports each episode, judged by the contract's ``episode`` criteria. It needs numpy, mujoco and
onnxruntime; nothing of the project that exported the policy.

    python examples/go2_client.py --export checkpoints/baseline-e/export --mjcf assets/go2/go2.xml \\
        --episodes 5 --step-height 0.05 0.15

What it assumes of the MJCF: a body named as the contract's base body with a free joint, and joints named as the
contract's. Whatever actuators drive those joints are replaced by position servos with the contract's gains and torque
limits, without a clamp of their own: the client clamps each target to the contract's range, as a robot's controller
must. Physics step, friction cone, impratio and foot condim are set to those the policy trained with.

``--dense-lidar N`` instead casts N random rays over the Mid-360's whole field each step and turns that cloud into the
policy's 96 points with the export folder's ``cloud_adapter.py`` (the path a real sensor's cloud takes).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime

TERRAIN_GROUP = 5
"""Geom group of the staircase: the only group the rays see."""
PLATFORM_OVERRUN_M = 2.0
"""The upper platform runs this far past the tile's far edge, so the robot never walks off a cliff."""
MID360_ELEVATION_DEG = (-7.0, 52.0)
"""The Mid-360's vertical field in its own frame (for ``--dense-lidar``)."""


@dataclass(frozen=True)
class Staircase:
    """A straight flight along +x in the world frame, centred on y = 0, on a floor at z = 0 (metres)."""

    step_height_m: float
    tread_m: float
    num_steps: int
    width_m: float
    start_x_m: float
    """x of the first riser."""
    x_min_m: float
    x_max_m: float
    """The tile along x: the base leaving [x_min, x_max] (or |y| > width / 2) ends the episode, judged."""

    @property
    def end_x_m(self) -> float:
        return self.start_x_m + self.num_steps * self.tread_m

    @property
    def total_height_m(self) -> float:
        return self.num_steps * self.step_height_m


def load_export(folder: str | Path) -> tuple[dict, onnxruntime.InferenceSession]:
    """The contract and an ONNX Runtime session of the folder's policy."""
    folder = Path(folder)
    contract = json.loads((folder / "export.json").read_text())
    if contract.get("contract_version") != 1:
        raise ValueError(f"{folder}/export.json: contract version {contract.get('contract_version')}, this client "
                         "reads version 1")
    session = onnxruntime.InferenceSession(str(folder / contract["deploy"]), providers=["CPUExecutionProvider"])
    return contract, session


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def _set_servos(spec: mujoco.MjSpec, contract: dict) -> None:
    """Every contract joint driven by one position servo with the contract's gains and torque limits, no clamp."""
    joints, control = contract["joints"]["names"], contract["control"]
    for act in list(spec.actuators):
        spec.delete(act)
    for name, kp, kd, torque in zip(joints, control["kp_nm_per_rad"], control["kd_nm_s_per_rad"],
                                    control["torque_limit_nm"]):
        if spec.joint(name) is None:
            raise ValueError(f"the MJCF has no joint {name!r} (the contract's joints: {joints})")
        act = spec.add_actuator(name=f"{name}_servo", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype, act.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm = np.array([kp] + [0.0] * 9)
        act.biasprm = np.array([0.0, -kp, -kd] + [0.0] * 7)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = torque


def _add_staircase(spec: mujoco.MjSpec, stairs: Staircase, terrain: dict) -> None:
    wb = spec.worldbody
    kw = dict(contype=1, conaffinity=2, group=TERRAIN_GROUP, condim=terrain["condim"], friction=terrain["friction"])
    wb.add_geom(name="client_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], **kw)
    hw = stairs.width_m / 2
    for k in range(stairs.num_steps):
        top = (k + 1) * stairs.step_height_m
        wb.add_geom(name=f"client_step_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                    pos=[stairs.start_x_m + (k + 0.5) * stairs.tread_m, 0, top / 2],
                    size=[stairs.tread_m / 2, hw, top / 2], **kw)
    x0, x1, top = stairs.end_x_m, stairs.x_max_m + PLATFORM_OVERRUN_M, stairs.total_height_m
    wb.add_geom(name="client_platform", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[(x0 + x1) / 2, 0, top / 2],
                size=[(x1 - x0) / 2, hw, top / 2], **kw)


@dataclass
class Scene:
    """A compiled robot + staircase and the addresses the client reads."""

    model: mujoco.MjModel
    data: mujoco.MjData
    stairs: Staircase
    free_q: int
    free_v: int
    joint_q: np.ndarray
    joint_v: np.ndarray
    fall_bodies: np.ndarray
    terrain_geoms: np.ndarray


def build_scene(mjcf: str | Path, contract: dict, stairs: Staircase) -> Scene:
    """The MJCF with the contract's servos, physics settings and ``stairs``, compiled."""
    spec = mujoco.MjSpec.from_file(str(mjcf))
    spec.option.timestep = contract["control"]["physics_dt_s"]
    contact = contract["trained_on"]["contact_model"]
    spec.option.cone = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL,
                        "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}[contact["cone"]]
    spec.option.impratio = contact["impratio"]
    for foot in contact["foot_geoms"]:
        if spec.geom(foot) is not None:
            spec.geom(foot).condim = contact["foot_condim"]
    _set_servos(spec, contract)
    _add_staircase(spec, stairs, contract["trained_on"]["terrain"])
    model = spec.compile()
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, contract["trained_on"]["robot_model"]["base_body"])
    free = [j for j in range(model.njnt) if model.jnt_bodyid[j] == base
            and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if base < 0 or not free:
        raise ValueError(f"{mjcf}: no free-jointed body named "
                         f"{contract['trained_on']['robot_model']['base_body']!r}")
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in contract["joints"]["names"]]
    fall = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
            for n in contract["episode"]["fall"]["contact_bodies"]]
    return Scene(model, mujoco.MjData(model), stairs, int(model.jnt_qposadr[free[0]]), int(model.jnt_dofadr[free[0]]),
                 model.jnt_qposadr[jids].copy(), model.jnt_dofadr[jids].copy(),
                 np.array([b for b in fall if b >= 0]), np.flatnonzero(model.geom_group == TERRAIN_GROUP))


def _geomgroup() -> np.ndarray:
    mask = np.zeros(6, dtype=np.uint8)
    mask[TERRAIN_GROUP] = 1
    return mask


def cast_rays(scene: Scene, origin: np.ndarray, dirs_world: np.ndarray, max_range_m: float) -> np.ndarray:
    """Distance along each unit ray (R, 3) from ``origin`` to the staircase, -1 where none within range."""
    n = len(dirs_world)
    dist, geom = np.empty(n), np.empty(n, dtype=np.int32)
    mujoco.mj_multiRay(scene.model, scene.data, origin, np.ascontiguousarray(dirs_world).ravel(), _geomgroup(), 1, -1,
                       geom, dist, None, n, max_range_m)
    return np.where((dist >= 0) & (dist <= max_range_m), dist, -1.0)


def base_pose(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Base position (3,) m and rotation (3, 3) base -> world."""
    q = scene.data.qpos[scene.free_q:scene.free_q + 7]
    return q[:3].copy(), _quat_to_mat(q[3:7] / np.linalg.norm(q[3:7]))


def lidar_cloud(scene: Scene, contract: dict, adapter=None, dense_rays: np.ndarray | None = None) -> np.ndarray:
    """The policy's cloud (R, 3) in the base frame: the contract's rays cast on the staircase, a miss the point at
    max range; with ``adapter`` and ``dense_rays`` (N, 3, sensor frame): the dense cast resampled by the adapter."""
    lidar = contract["lidar"]
    pos, rot = base_pose(scene)
    mount_p = np.asarray(lidar["mount"]["position_m"])
    mount_r = np.asarray(lidar["mount"]["rotation_sensor_to_base"])
    dirs_s = np.asarray(lidar["ray_directions_sensor"]) if dense_rays is None else dense_rays
    origin = pos + rot @ mount_p
    dist = cast_rays(scene, origin, dirs_s @ (rot @ mount_r).T, lidar["max_range_m"])
    if adapter is not None:
        cloud_sensor = dirs_s[dist >= 0] * dist[dist >= 0, None]
        return adapter.policy_points(cloud_sensor, contract)[0].astype(np.float64)
    dist = np.where(dist >= 0, dist, lidar["max_range_m"])
    return mount_p + dist[:, None] * (dirs_s @ mount_r.T)


def yaw_of(rot: np.ndarray) -> float:
    """Heading of a base rotation, rad."""
    return math.atan2(rot[1, 0], rot[0, 0])


def command(contract: dict, vx_mps: float, heading_rad: float, yaw_rad: float) -> np.ndarray:
    """(vx, vy, yaw rate) by the contract's heading hold."""
    rule = contract["command"]["yaw_rate_radps"]
    err = (heading_rad - yaw_rad + math.pi) % (2 * math.pi) - math.pi
    rate = float(np.clip(rule["heading_stiffness"] * err, -rule["limit"], rule["limit"]))
    return np.array([vx_mps, contract["command"]["vy_mps"], rate])


def observation(scene: Scene, contract: dict, last_action: np.ndarray, heading_rad: float, vx_mps: float,
                cloud: np.ndarray | None = None) -> np.ndarray:
    """The policy's ``obs`` (D,) float32, each term written into the contract's columns."""
    d = scene.data
    pos, rot = base_pose(scene)
    q = d.qpos[scene.free_q:scene.free_q + 7]
    w, x, y, z = q[3:7] / np.linalg.norm(q[3:7])
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    terms = {
        "base_ang_vel": d.qvel[scene.free_v + 3:scene.free_v + 6],
        "projected_gravity": rot.T @ np.array([0.0, 0.0, -1.0]),
        "command": command(contract, vx_mps, heading_rad, yaw),
        "joint_pos": d.qpos[scene.joint_q] - np.asarray(contract["joints"]["default_pose_rad"]),
        "joint_vel": d.qvel[scene.joint_v],
        "last_action": last_action,
    }
    obs = np.zeros(contract["observation"]["dim"], dtype=np.float32)
    for group in contract["observation"]["groups"]:
        for term in group["terms"]:
            a, b = term["columns"]
            if term["name"] == "points":
                value = (lidar_cloud(scene, contract) if cloud is None else cloud).ravel()
            elif term["name"] in terms:
                value = terms[term["name"]]
            else:
                raise ValueError(f"this client cannot build observation term {term['name']!r} (privileged: "
                                 f"{term.get('privileged')})")
            obs[a:b] = value
    return obs


def joint_targets(contract: dict, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(clipped actions, joint targets clamped to the contract's ranges), rad."""
    act = contract["action"]
    clipped = np.clip(actions, -act["clip"], act["clip"])
    target = np.asarray(contract["joints"]["default_pose_rad"]) + act["scale"] * clipped
    lo, hi = np.asarray(act["target_clamp_rad"]).T
    return clipped, np.clip(target, lo, hi)


def ground_under(scene: Scene, x: float, y: float) -> float:
    """Terrain height (m) under a world point: a ray straight down onto the staircase."""
    dist = cast_rays(scene, np.array([x, y, 50.0]), np.array([[0.0, 0.0, -1.0]]), 100.0)[0]
    return 50.0 - dist if dist >= 0 else 0.0


def fell(scene: Scene, contract: dict) -> str:
    """Why the robot fell by the contract's criteria ('' if it did not)."""
    m, d, crit = scene.model, scene.data, contract["episode"]["fall"]
    for g1, g2 in d.contact.geom[:d.ncon]:
        for robot, other in ((int(g1), int(g2)), (int(g2), int(g1))):
            if other in scene.terrain_geoms and m.geom_bodyid[robot] in scene.fall_bodies:
                return f"{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[robot])} contact"
    pos, rot = base_pose(scene)
    if pos[2] - ground_under(scene, pos[0], pos[1]) < crit["min_base_height_m"]:
        return "base too low"
    if (rot.T @ np.array([0.0, 0.0, -1.0]))[2] > -math.cos(crit["max_tilt_rad"]):
        return "tipped over"
    return ""


def place(scene: Scene, contract: dict, x: float, y: float, yaw: float) -> None:
    """The episode's start: base over (x, y) facing ``yaw`` at the contract's height, default pose, at rest."""
    d = scene.data
    mujoco.mj_resetData(scene.model, d)
    mujoco.mj_forward(scene.model, d)
    z = ground_under(scene, x, y) + contract["episode"]["start"]["base_height_above_terrain_m"]
    d.qpos[scene.free_q:scene.free_q + 7] = [x, y, z, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    default = np.asarray(contract["joints"]["default_pose_rad"])
    d.qpos[scene.joint_q] = default
    d.qvel[:] = 0.0
    d.ctrl[:] = default
    mujoco.mj_forward(scene.model, d)


@dataclass
class Episode:
    """One judged episode (metres, seconds)."""

    success: bool
    ending: str
    steps: int
    progress_m: float
    delta_z_m: float
    h_target_m: float


def run_episode(scene: Scene, contract: dict, session: onnxruntime.InferenceSession, start_xy_yaw=(0.0, 0.0, 0.0),
                vx_mps: float | None = None, adapter=None, dense_rays: int = 0, seed: int = 0) -> Episode:
    """One episode from ``start_xy_yaw`` walking +x, judged by the contract."""
    vx = contract["command"]["vx_mps"]["evaluation"] if vx_mps is None else vx_mps
    x0, y0, yaw0 = start_xy_yaw
    place(scene, contract, x0, y0, yaw0)
    ground0 = ground_under(scene, x0, y0)
    rng = np.random.default_rng(seed)
    h_spec = contract["hidden_state"]
    h = np.zeros(h_spec["shape"], dtype=np.float32) if h_spec else None
    last = np.zeros(contract["action"]["dim"])
    substeps = contract["control"]["physics_steps_per_action"]
    max_steps = int(round(contract["episode"]["length_s"] * contract["control"]["rate_hz"]))
    s, ending = scene.stairs, "time-out"
    for step in range(1, max_steps + 1):
        cloud = None
        if adapter is not None:
            dirs = _random_mid360_rays(rng, dense_rays)
            cloud = lidar_cloud(scene, contract, adapter, dirs)
        obs = observation(scene, contract, last, 0.0, vx, cloud)[None]
        feeds = {"obs": obs} if h is None else {"obs": obs, "h_in": h}
        out = session.run(None, feeds)
        if h is not None:
            h = out[1]
        last, target = joint_targets(contract, out[0][0].astype(np.float64))
        scene.data.ctrl[:] = target
        mujoco.mj_step(scene.model, scene.data, nstep=substeps)
        why = fell(scene, contract)
        if why:
            ending = f"fell: {why}"
            break
        pos, _ = base_pose(scene)
        if not (s.x_min_m <= pos[0] <= s.x_max_m) or abs(pos[1]) > s.width_m / 2:
            ending = "reached the tile edge"
            break
    pos, _ = base_pose(scene)
    crit = contract["episode"]["success"]
    progress = float(np.hypot(pos[0] - x0, pos[1] - y0))
    dz = ground_under(scene, pos[0], pos[1]) - ground0
    h_target = crit["height_fraction"] * s.total_height_m
    ok = not ending.startswith("fell") and (s.total_height_m == 0 or (progress >= crit["progress_min_m"]
                                                                       and dz >= h_target))
    return Episode(bool(ok), ending, step, progress, float(dz), float(h_target))


def _random_mid360_rays(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` directions spread uniformly over the Mid-360's field (360 deg x -7..52 deg), sensor frame."""
    lo, hi = np.sin(np.deg2rad(MID360_ELEVATION_DEG))
    z = rng.uniform(lo, hi, n)
    az = rng.uniform(-np.pi, np.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(az), r * np.sin(az), z], axis=1)


def load_adapter(folder: str | Path):
    """The export folder's ``cloud_adapter.py`` as a module."""
    path = Path(folder) / "cloud_adapter.py"
    spec = importlib.util.spec_from_file_location("cloud_adapter", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def default_staircase(contract: dict, step_height_m: float) -> Staircase:
    """A flight like the training's: its tread, step count and width, the first riser at the trained distance from
    the start (x = 0), the tile ending 2.8 m past the top and 1 m behind the start."""
    st = contract["trained_on"]["stairs"]
    start = st["first_riser_from_start_m"]
    end = start + st["num_steps"] * st["tread_m"]
    return Staircase(step_height_m, st["tread_m"], st["num_steps"], st["flight_width_m"], start, -1.0, end + 2.8)


def main(argv: list[str] | None = None) -> int:
    """CLI: run ``--episodes`` episodes and print one line each, then the success rate."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", required=True, help="the export folder (export.json, policy.onnx)")
    p.add_argument("--mjcf", required=True, help="a Go2 MJCF (robot only; the client adds the staircase)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--step-height", type=float, nargs=2, default=(0.05, 0.15), metavar=("MIN", "MAX"),
                   help="step heights (m) drawn uniformly per episode (default: the medium group)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--vx", type=float, default=None, help="forward command, m/s (default: the contract's)")
    p.add_argument("--dense-lidar", type=int, default=0, metavar="N",
                   help="cast N random Mid-360 rays per step and resample them with the export's cloud_adapter.py")
    a = p.parse_args(argv)
    contract, session = load_export(a.export)
    adapter = load_adapter(a.export) if a.dense_lidar > 0 else None
    rng = np.random.default_rng(a.seed)
    wins = 0
    for k in range(a.episodes):
        height = float(rng.uniform(*a.step_height))
        scene = build_scene(a.mjcf, contract, default_staircase(contract, height))
        ep = run_episode(scene, contract, session, adapter=adapter, dense_rays=a.dense_lidar, seed=a.seed + k,
                         vx_mps=a.vx)
        wins += ep.success
        print(f"episode {k + 1}: {'success' if ep.success else 'failure'} ({ep.ending}) step height {height:.3f} m, "
              f"{ep.steps} steps, progress {ep.progress_m:.2f} m, rise {ep.delta_z_m:.2f} m "
              f"(needs {ep.h_target_m:.2f})")
    print(f"{wins}/{a.episodes} successes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
