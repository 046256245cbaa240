"""The deployment contract (``export.json``): everything a robot-side client needs to feed the exported policy and use
its outputs, read from the env config the policy was trained with (``policy_env_cfg``) and from the MJCF that config
compiles, never typed in a second time. A fact it cannot read from them (no env config, an actuator that is not a
position servo, a LiDAR site not on the base, a group it cannot describe) is a :class:`ContractError`, and nothing is
written.

Sections (``CONTRACT_VERSION`` 1): ``observation`` (each group and term with columns, units, frame, scale, and whether
the ONNX graph normalises it), ``command``, ``joints`` (names in the policy's order, default pose, ranges),
``action`` (scale, clip, the required clamp to the joint ranges), ``control`` (rate, PD gains, torque limits),
``lidar`` (mount pose, the ray directions as numbers, order, range, miss value, point frame and order),
``hidden_state``, ``episode`` (start pose, fall and success criteria) and ``trained_on`` (robot model, contact
model, stair envelope, flight width, commands).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

from workbench.config import (DEFAULT_JOINT_POS, DIFFICULTY_GROUPS, FOOT_NAMES, JOINT_NAMES, JUDGE_FALL_CONTACTS,
                              EnvCfg)
from workbench.mdp.observations import TERM_DOCS, layout_for
from workbench.sensors.lidar import ray_pattern
from workbench.utils.rotations import quat_to_mat

CONTRACT_VERSION = 1
CLOUD_GROUPS = ("policy_pc", "pointcloud")
"""Groups that hold the LiDAR cloud (``policy_pc`` is what the encoder reads; ``pointcloud`` the raw scan)."""


class ContractError(RuntimeError):
    """The export cannot back a field of the contract from the config and model the policy was trained with."""


def _columns(start: int, stop: int) -> list[int]:
    return [int(start), int(stop)]


def _normalised_groups(actor) -> set[str]:
    """Groups the exported graph normalises itself (running mean/std inside the ONNX graph)."""
    normaliser = getattr(actor, "obs_normalizer", None)
    if normaliser is None or isinstance(normaliser, torch.nn.Identity):
        return set()
    return set(getattr(actor, "proprio_groups", actor.obs_groups))


def _group_terms(group: str, layout, cfg: EnvCfg) -> list[dict[str, Any]]:
    """The terms of one group, columns relative to the group."""
    if group in ("proprio", "critic"):
        slices = layout.proprio if group == "proprio" else layout.critic
        out = []
        for name, sl in slices.items():
            if name == "proprio":  # critic's first term: the proprio group again
                out.extend(_group_terms("proprio", layout, cfg))
                continue
            doc = TERM_DOCS.get(name)
            if doc is None:
                raise ContractError(f"observation term {name!r} of group {group!r} has no description in "
                                    "workbench.mdp.observations.TERM_DOCS")
            out.append({"name": name, "columns": _columns(sl.start, sl.stop), **dataclasses.asdict(doc)})
        return out
    if group in CLOUD_GROUPS:
        if cfg.obs.mask_pc:
            meaning = "zeros (the policy was trained with its cloud masked)"
        elif group == "policy_pc" and cfg.pc_blend < 1.0:
            meaning = (f"the LiDAR cloud (trained with it in {cfg.pc_blend:.0%} of episodes, the privileged reference "
                       "cloud in the rest; feed the LiDAR cloud)")
        else:
            meaning = "the LiDAR cloud"
        return [{"name": "points", "columns": _columns(0, 3 * layout.num_rays), "units": "m", "frame": "base",
                 "meaning": f"{meaning}: {layout.num_rays} points (x, y, z), point-major in the lidar section's ray "
                            "order", "scale": 1.0, "privileged": False}]
    raise ContractError(f"the policy reads observation group {group!r}, which the contract cannot describe")


def observation_section(actor, cfg: EnvCfg, obs_dims: dict[str, int]) -> dict[str, Any]:
    """Groups in the order the graph's ``obs`` concatenates them, each with its columns and terms."""
    layout = layout_for(cfg)
    normalised = _normalised_groups(actor)
    groups, start = [], 0
    for g in actor.obs_groups:
        width = layout.dims.get(g)
        if width is None or width != obs_dims.get(g):
            raise ContractError(f"group {g!r}: the checkpoint's width {obs_dims.get(g)} differs from the env "
                                f"config's {width}")
        terms = _group_terms(g, layout, cfg)
        for t in terms:
            t["columns"] = [t["columns"][0] + start, t["columns"][1] + start]
            t["normalised_in_graph"] = g in normalised
        groups.append({"name": g, "columns": _columns(start, start + width), "terms": terms})
        start += width
    noise = ({k: getattr(cfg.obs, k) for k in ("ang_vel_noise", "gravity_noise", "joint_pos_noise",
                                                "joint_vel_noise", "pointcloud_noise_m")} if cfg.obs.noise else None)
    return {"dim": start, "dtype": "float32", "groups": groups,
            "normalisation": "the graph applies its own running mean/std to the terms marked normalised_in_graph: "
                             "feed raw values",
            "trained_with_noise": noise}


def command_section(cfg: EnvCfg, eval_vx_mps: float) -> dict[str, Any]:
    """How the (vx, vy, yaw rate) command is set."""
    c = cfg.command
    return {
        "vx_mps": {"evaluation": eval_vx_mps, "trained_range": [c.vx_min_mps, c.vx_max_mps],
                   "trained_stairs_min": c.stair_vx_min_mps, "curriculum_limit": c.vx_limit_mps},
        "vy_mps": 0.0,
        "yaw_rate_radps": {"rule": "clip(heading_stiffness * wrap(heading - yaw), -limit, limit)",
                           "heading_stiffness": c.heading_stiffness, "limit": c.yaw_rate_limit_radps,
                           "heading": "the world yaw to walk along (the stairs' axis, up or down)",
                           "yaw": "atan2(2 (w z + x y), 1 - 2 (y^2 + z^2)) of the base quaternion (w, x, y, z)",
                           "wrap": "to [-pi, pi)"},
    }


def _actuators(model: mujoco.MjModel) -> list[int]:
    """Actuator id per policy joint; a ContractError unless each joint has exactly one."""
    ids = []
    for name in JOINT_NAMES:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        acts = [a for a in range(model.nu) if model.actuator_trnid[a, 0] == jid
                and model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT]
        if len(acts) != 1:
            raise ContractError(f"joint {name}: {len(acts)} actuators drive it in the MJCF, expected one")
        ids.append(acts[0])
    if ids != list(range(len(JOINT_NAMES))):
        raise ContractError(f"the MJCF's actuators are not in the policy's joint order {list(JOINT_NAMES)}")
    return ids


def joint_sections(model: mujoco.MjModel, cfg: EnvCfg) -> dict[str, dict[str, Any]]:
    """``joints``, ``action`` and ``control``: read from the compiled MJCF's joints and position servos."""
    acts = _actuators(model)
    kp, kd, torque, clamp = [], [], [], []
    for name, a in zip(JOINT_NAMES, acts):
        servo = (model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                 and model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
                 and np.isclose(model.actuator_biasprm[a, 1], -model.actuator_gainprm[a, 0]))
        if not servo:
            raise ContractError(f"actuator of {name} is not a position servo (kp (q* - q) - kd qdot)")
        if not model.actuator_ctrllimited[a] or not model.actuator_forcelimited[a]:
            raise ContractError(f"actuator of {name} has no ctrlrange or no forcerange: the targets' clamp or the "
                                "torque limit the policy trained with is not defined")
        kp.append(float(model.actuator_gainprm[a, 0]))
        kd.append(float(-model.actuator_biasprm[a, 2]))
        torque.append([float(v) for v in model.actuator_forcerange[a]])
        clamp.append([float(v) for v in model.actuator_ctrlrange[a]])
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
    ranges = [[float(v) for v in model.jnt_range[j]] for j in jids]
    dt = cfg.sim.physics_dt_s * cfg.sim.decimation
    return {
        "joints": {"names": list(JOINT_NAMES), "order": "FR, FL, RR, RL x (hip, thigh, calf): Unitree's order",
                   "default_pose_rad": list(DEFAULT_JOINT_POS), "ranges_rad": ranges},
        "action": {
            "dim": len(JOINT_NAMES), "clip": cfg.action.clip, "scale": cfg.action.scale,
            "target_rad": "clamp(default_pose_rad + scale * clip(actions, -clip, clip), target_clamp_rad)",
            "target_clamp_rad": clamp, "clamp_required": True,
            "why_clamp": "the policy trained with position servos that clamp their targets to these ranges (the "
                         "MJCF's ctrlrange); it asks for targets beyond them on most steps, and a robot's joint "
                         "controller does not clamp for it",
            "last_action": "the clipped, unscaled actions feed the next observation's last_action term",
        },
        "control": {"rate_hz": 1.0 / dt, "period_s": dt, "physics_dt_s": cfg.sim.physics_dt_s,
                    "physics_steps_per_action": cfg.sim.decimation,
                    "pd": "torque = clip(kp (target - q) - kd qdot, torque_limit_nm), each physics step",
                    "kp_nm_per_rad": kp, "kd_nm_s_per_rad": kd, "torque_limit_nm": torque},
    }


def lidar_section(model: mujoco.MjModel, cfg: EnvCfg) -> dict[str, Any]:
    """Mount pose on the base, ray directions in the sensor frame, order, range, miss value, point frame/order."""
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, cfg.lidar.site_name)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    if site < 0 or model.site_bodyid[site] != base:
        raise ContractError(f"the LiDAR site {cfg.lidar.site_name!r} is not on the base body: its pose on the base "
                            "is not a constant the contract can state")
    lc = cfg.lidar
    pattern = ray_pattern(lc)
    quat = model.site_quat[site].copy()
    return {
        "sensor": "Livox Mid-360 subset (the sensor frame is the Mid-360's own: z its axis)",
        "mount": {"body": "base", "position_m": [float(v) for v in model.site_pos[site]],
                  "quaternion_wxyz": [float(v) for v in quat],
                  "rotation_sensor_to_base": quat_to_mat(quat).tolist()},
        "num_rays": len(pattern),
        "azimuths_deg": np.linspace(-lc.azimuth_half_deg, lc.azimuth_half_deg, lc.num_azimuth).tolist(),
        "elevations_deg": np.linspace(lc.elevation_min_deg, lc.elevation_max_deg, lc.num_elevation).tolist(),
        "order": f"ray r = e * {lc.num_azimuth} + a: elevation index e (low to high) major, azimuth index a (right "
                 "to left)",
        "ray_directions_sensor": pattern.tolist(),
        "direction": "(cos el cos az, cos el sin az, sin el) in the sensor frame",
        "max_range_m": lc.max_range_m,
        "sees": "terrain only (never the robot's own body)",
        "miss": "a ray with no terrain within max_range_m reports the point max_range_m along it",
        "point": "p_base = position_m + dist * rotation_sensor_to_base @ direction",
        "points_frame": "base", "points_layout": "point-major: x0, y0, z0, x1, ... in ray order",
    }


def hidden_state_section(graph) -> dict[str, Any] | None:
    """How the recurrent state starts, resets and is carried (None for a stateless MLP)."""
    if not getattr(graph, "is_recurrent", False):
        return None
    return {"input": "h_in", "output": "h_out", "shape": [int(graph.num_layers), 1, int(graph.hidden_size)],
            "dtype": "float32", "start": "zeros", "reset": "zeros at every episode start (the robot stands at the "
            "default pose, the policy takes over)", "carry": "feed each step's h_out as the next step's h_in"}


def episode_section(model: mujoco.MjModel, cfg: EnvCfg, spawn_height_m: float) -> dict[str, Any]:
    """The start pose and the judge's fall and success criteria (as ``eval`` scores an episode)."""
    o, t = cfg.outcome, cfg.termination
    return {
        "length_s": cfg.sim.episode_length_s,
        "start": {"base_height_above_terrain_m": spawn_height_m, "joints": "default pose", "velocities": "zero",
                  "last_action": "zeros", "hidden_state": "zeros"},
        "fall": {"contact_bodies": list(JUDGE_FALL_CONTACTS), "min_base_height_m": t.min_base_height_m,
                 "max_tilt_rad": t.max_tilt_rad,
                 "rule": "a fall ends the episode: a terrain contact of one of contact_bodies, the base lower than "
                         "min_base_height_m above the terrain under it, or its z axis tilted more than max_tilt_rad"},
        "success": {"progress_min_m": o.progress_min_m, "height_fraction": o.height_fraction,
                    "rule": "the episode ends by time-out or by the base leaving the tile, without a fall; on stairs "
                            "also: moved >= progress_min_m horizontally from the start, and the terrain under the "
                            "base rose (ascent) / fell (descent) by >= height_fraction x the flight's total height"},
    }


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def trained_on_section(model: mujoco.MjModel, cfg: EnvCfg) -> dict[str, Any]:
    """Robot model, contact model, stair envelope, flight width and the training's randomisation."""
    xml = Path(cfg.sim.xml_path)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    cur = cfg.curriculum
    if cur.enabled:
        groups = list(dict.fromkeys(cur.levels[cur.min_level:cur.max_level + 1]))
        tasks = list(cur.tasks)
    else:
        groups, tasks = [cfg.difficulty], [cfg.task]
    unknown = [g for g in groups if g not in DIFFICULTY_GROUPS]
    if unknown:
        raise ContractError(f"training difficulty groups {unknown} are not known")
    heights = [DIFFICULTY_GROUPS[g] for g in groups]
    s = cfg.stairs
    return {
        "robot_model": {"mjcf": xml.name, "sha256": _sha256(xml), "mass_kg": float(model.body_mass.sum()),
                        "base_body": "base"},
        "contact_model": {"name": cfg.sim.contacts, **cfg.sim.contact_model(), "foot_geoms": list(FOOT_NAMES),
                          "mixed_in_training": list(cfg.randomization.contact_models)},
        "terrain": {"friction": [float(v) for v in model.geom_friction[floor]],
                    "condim": int(model.geom_condim[floor]),
                    "shape": "a floor plane; each step a solid box from the floor to its top"},
        "stairs": {"tasks": tasks, "difficulty_groups": {g: list(DIFFICULTY_GROUPS[g]) for g in groups},
                   "step_height_m": [min(h[0] for h in heights), max(h[1] for h in heights)],
                   "tread_m": s.tread_m, "num_steps": s.num_steps, "flight_width_m": min(s.stair_width_m,
                                                                                        s.tile_width_m),
                   "first_riser_from_start_m": s.spawn_gap_m},
        "randomisation": {"enabled": cfg.randomization.enabled,
                          "friction_range": list(cfg.randomization.friction_range),
                          "added_base_mass_kg": list(cfg.randomization.added_base_mass_kg)}
        if cfg.randomization.enabled else None,
    }


def build_contract(policy, env_cfg: EnvCfg | None, graph, eval_vx_mps: float, spawn_height_m: float) -> dict:
    """The whole contract for ``policy`` (a ``LoadedPolicy``) trained with ``env_cfg``; ``graph``: its stateless
    export graph. Raises ``ContractError`` naming the first field it cannot back."""
    from workbench.sim.model import AssetError, compile_model
    from workbench.terrain.stairs import make_stairs

    if env_cfg is None:
        raise ContractError("no env config beside the checkpoint: the observation, action and sensor facts the "
                            "policy was trained with are unknown")
    try:
        model, _ = compile_model(env_cfg, make_stairs(env_cfg.stairs, "flat", "flat", np.random.default_rng(0)))
    except (AssetError, ValueError) as exc:
        raise ContractError(f"cannot compile the robot the policy was trained with: {exc}") from None
    actor = policy.actor
    obs = observation_section(actor, env_cfg, policy.obs_dims)
    reads_cloud = any(g in CLOUD_GROUPS for g in actor.obs_groups)
    return {
        "contract_version": CONTRACT_VERSION,
        "policy": {"kind": policy.kind, "checkpoint": None if policy.path is None else Path(policy.path).name,
                   "recurrent": bool(getattr(graph, "is_recurrent", False))},
        "observation": obs,
        "command": command_section(env_cfg, eval_vx_mps),
        **joint_sections(model, env_cfg),
        "lidar": lidar_section(model, env_cfg) if reads_cloud else None,
        "hidden_state": hidden_state_section(graph),
        "episode": episode_section(model, env_cfg, spawn_height_m),
        "trained_on": trained_on_section(model, env_cfg),
    }
