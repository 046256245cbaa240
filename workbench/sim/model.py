"""assets/go2/go2.xml + a stair tile -> one compiled ``MjModel`` (built with MjSpec).

The world adds, to the robot: a floor plane, lights, ``max_steps + 1`` box slots for the stairs
(group 0, the only geoms the LiDAR sees), and the sensors the MDP reads in C inside the batch threads:
per-foot net contact force (for stumbles and air time), and "found" contact counts for the bodies whose
terrain contact is a fall (trunk/head, thighs) or is discouraged (calves).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from workbench.config import FOOT_NAMES, JOINT_NAMES, LEG_NAMES, EnvCfg, SimCfg
from workbench.terrain.stairs import StairGeometry, box_layout

TERRAIN_GROUP = 0
CALF_GEOMS: tuple[str, ...] = tuple(
    f"{leg}_calf_{part}_collision" for leg in LEG_NAMES for part in ("upper", "lower")
)


class AssetError(RuntimeError):
    """The robot description is missing or cannot be compiled."""


@dataclass(frozen=True)
class ModelIndex:
    """Ids and sensordata slices the env needs, resolved once per compiled model."""

    stair_geom_ids: np.ndarray
    """(max_steps + 1,) geom ids of the stair slots (last = platform)."""
    floor_geom_id: int
    lidar_site_id: int
    base_body_id: int
    foot_geom_ids: np.ndarray
    foot_force_adr: np.ndarray
    """(4,) sensordata addresses of each foot's net contact force (3 floats, world frame)."""
    foot_found_adr: np.ndarray
    foot_pos_adr: np.ndarray
    """(4,) sensordata addresses of each foot sphere's world position (3 floats)."""
    foot_vel_adr: np.ndarray
    """(4,) sensordata addresses of each foot sphere's world linear velocity (3 floats)."""
    foot_radius_m: float
    fall_found_adr: np.ndarray
    """sensordata addresses of contact counts whose non-zero value is a fall."""
    calf_found_adr: np.ndarray
    """(8,) contact counts of the calf cylinders, leg-major (FR upper, FR lower, FL upper, ...)."""
    penalised_found_adr: np.ndarray
    """contact counts of ``TerminationCfg.penalised_contacts`` (each touching part costs ``RewardCfg.body_contacts``)."""
    default_qpos: np.ndarray
    """(19,) the 'home' keyframe."""
    trunk_bottom_corners_b: np.ndarray
    """(4, 3) m: the bottom corners of the trunk box ``base_collision`` in the base frame (front right, front left,
    rear right, rear left)."""
    head_sphere_b: np.ndarray
    """(3,) m: the centre of the head's sphere ``head_sphere_collision`` in the base frame."""
    head_sphere_radius_m: float
    """Radius of ``head_sphere_collision``."""
    knee_pos_adr: np.ndarray
    """(4,) sensordata addresses of each knee's world position (the calf body's origin; 3 floats)."""
    knee_radius_m: float
    """Half-thickness (m) of the thigh box in the leg's plane: how far its lower end reaches below the knee."""
    joint_range_rad: np.ndarray
    """(12, 2) rad: each actuated joint's [lower, upper] range (``model.jnt_range``), in ``JOINT_NAMES`` order. Joint
    targets are clamped to it (``Go2StairsEnv.step``), as a robot's joint controller must clamp them."""


def load_robot_spec(xml_path: str | Path) -> mujoco.MjSpec:
    """Parse the robot MJCF, turning MuJoCo's errors into an ``AssetError`` naming the file."""
    path = Path(xml_path)
    if not path.is_file():
        raise AssetError(f"robot description not found: {path} (expected the Go2 MJCF shipped in assets/go2/)")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with parser details
        raise AssetError(f"cannot parse robot description {path}: {exc}") from None
    missing = [j for j in JOINT_NAMES if spec.joint(j) is None]
    if missing:
        raise AssetError(f"robot description {path} lacks joints {missing}")
    return spec


def _add_world(spec: mujoco.MjSpec, cfg: EnvCfg, geom: StairGeometry) -> None:
    wb = spec.worldbody
    spec.add_texture(
        name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.30, 0.33, 0.37], rgb2=[0.24, 0.27, 0.30], width=512, height=512, mark=mujoco.mjtMark.mjMARK_EDGE,
        markrgb=[0.45, 0.5, 0.55],
    )
    spec.add_texture(
        name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.68, 0.82], rgb2=[0.12, 0.14, 0.18], width=256, height=256,
    )
    spec.add_material(name="floor", textures=["", "grid"], texrepeat=[8, 8], reflectance=0.05)
    spec.add_material(name="stairs", rgba=[0.78, 0.62, 0.42, 1.0], specular=0.2)
    spec.add_material(name="platform", rgba=[0.70, 0.55, 0.38, 1.0], specular=0.2)
    wb.add_light(name="sun", pos=[0, 0, 6], dir=[0.3, 0.2, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                 diffuse=[0.7, 0.7, 0.7], castshadow=True)
    wb.add_light(name="fill", pos=[-3, -3, 4], dir=[0.5, 0.5, -0.6], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                 diffuse=[0.3, 0.3, 0.32], castshadow=False)
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="floor",
                contype=1, conaffinity=2, group=TERRAIN_GROUP, condim=3, friction=[1.0, 0.005, 0.0001])
    pos, half = box_layout(geom, cfg.stairs.max_steps)
    for k in range(cfg.stairs.max_steps + 1):
        name = "platform" if k == cfg.stairs.max_steps else f"stair_{k}"
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos[k], size=half[k],
                    material="platform" if k == cfg.stairs.max_steps else "stairs",
                    contype=1, conaffinity=2, group=TERRAIN_GROUP, condim=3, friction=[1.0, 0.005, 0.0001])


def _add_sensors(spec: mujoco.MjSpec, cfg: EnvCfg) -> None:
    found = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
    force = 1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
    contact = mujoco.mjtSensor.mjSENS_CONTACT
    geom_t, body_t = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY
    # reduce = 3: "netforce" (sum over matching contacts, world frame); intprm = [dataspec, reduce, num].
    for foot in FOOT_NAMES:
        spec.add_sensor(name=f"{foot}_contact", type=contact, objtype=geom_t, objname=foot,
                        reftype=body_t, refname="world", intprm=[found | force, 3, 1])
    # Foot kinematics for the swing-clearance reward, computed in C with the rest of the step.
    for foot in FOOT_NAMES:
        spec.add_sensor(name=f"{foot}_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=geom_t, objname=foot)
        spec.add_sensor(name=f"{foot}_vel", type=mujoco.mjtSensor.mjSENS_FRAMELINVEL, objtype=geom_t, objname=foot)
    # Knee positions (the calf body's origin, the thigh box's lower end) for the knee-clearance reward.
    for leg in LEG_NAMES:
        spec.add_sensor(name=f"{leg}_knee_pos", type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                        objtype=mujoco.mjtObj.mjOBJ_XBODY, objname=f"{leg}_calf")  # XBODY: the frame, not the COM
    # Shin contacts: the calf's two cylinders only (the foot sphere belongs to the calf body too).
    for geom in CALF_GEOMS:
        spec.add_sensor(name=f"{geom}_contact", type=contact, objtype=geom_t, objname=geom,
                        reftype=body_t, refname="world", intprm=[found, 3, 1])
    term = cfg.termination
    for name in dict.fromkeys(term.fall_contact_bodies + term.penalised_contacts):
        if spec.geom(name) is not None:
            objtype = geom_t
        elif spec.body(name) is not None:
            objtype = body_t
        else:
            raise AssetError(f"termination: the robot description has no body or geom {name!r}")
        if name in CALF_GEOMS:
            continue  # has its sensor already
        spec.add_sensor(name=f"{name}_contact", type=contact, objtype=objtype, objname=name,
                        reftype=body_t, refname="world", intprm=[found, 3, 1])


CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


class ContactMix:
    """Per-env contact models drawn from named settings (``RandomizationCfg.contact_models``) at each reset: the
    batch's per-simulation friction cone, impratio and foot condim (``Batch.expand``), which a simulation steps with
    exactly as a model compiled with that setting would."""

    def __init__(self, batch, names: tuple[str, ...], foot_geom_ids: np.ndarray) -> None:
        if not names:
            raise ValueError("ContactMix needs at least one named contact model")
        models = [SimCfg(contacts=name).contact_model() for name in names]  # ValueError for an unknown name
        self.names = tuple(names)
        self._cone = np.array([int(CONES[m["cone"]]) for m in models])
        self._impratio = np.array([float(m["impratio"]) for m in models])
        self._condim = np.array([int(m["foot_condim"]) for m in models])
        self._feet = np.asarray(foot_geom_ids)
        self._live = batch.expand("opt.cone"), batch.expand("opt.impratio"), batch.expand("geom_condim")

    def draw(self, ids: np.ndarray, rng: np.random.Generator) -> None:
        """Give envs ``ids`` a uniformly drawn setting each. The caller runs ``set_const(ids)``."""
        k = rng.integers(len(self.names), size=len(ids))
        cone, impratio, condim = self._live
        cone[ids] = self._cone[k]
        impratio[ids] = self._impratio[k]
        condim[np.ix_(ids, self._feet)] = self._condim[k][:, None]

    def current(self) -> list[str]:
        """The named setting each simulation steps with now, read back from the batch's fields."""
        cone, impratio, condim = self._live
        table = {(c, i, d): n for n, c, i, d in zip(self.names, self._cone, self._impratio, self._condim)}
        return [table[(c, i, d)] for c, i, d in zip(cone, impratio, condim[:, self._feet[0]])]


def _apply_contact_overrides(spec: mujoco.MjSpec, cfg: EnvCfg) -> None:
    """The contact model ``SimCfg.contact_model()`` resolves (named setting + overrides) replaces the MJCF's."""
    model = cfg.sim.contact_model()
    if model["cone"] not in CONES:
        raise ValueError(f"sim.contact_cone must be one of {list(CONES)}, got {model['cone']!r}")
    spec.option.cone = CONES[model["cone"]]
    if not model["impratio"] >= 1.0:
        raise ValueError(f"sim.contact_impratio must be >= 1, got {model['impratio']}")
    spec.option.impratio = float(model["impratio"])
    if model["foot_condim"] not in (1, 3, 4, 6):
        raise ValueError(f"sim.foot_condim must be 1, 3, 4 or 6, got {model['foot_condim']}")
    for foot in FOOT_NAMES:
        spec.geom(foot).condim = int(model["foot_condim"])


def build_spec(cfg: EnvCfg, geom: StairGeometry) -> mujoco.MjSpec:
    """The full scene as an editable spec: robot + floor + stairs + sensors."""
    spec = load_robot_spec(cfg.sim.xml_path)
    spec.option.timestep = cfg.sim.physics_dt_s
    # The world body's static BVH is built at compile time from the first tile; tiles written later in place
    # (taller stairs, other treads) would fall outside it and their contacts be missed. Without the midphase,
    # the broadphase's per-geom bounds (which write_stairs keeps current) decide; it costs ~6 % of a step.
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    _apply_contact_overrides(spec, cfg)
    _add_world(spec, cfg, geom)
    _add_sensors(spec, cfg)
    return spec


def compile_model(cfg: EnvCfg, geom: StairGeometry) -> tuple[mujoco.MjModel, ModelIndex]:
    """Compile the scene and resolve the ids the env reads."""
    spec = build_spec(cfg, geom)
    try:
        model = spec.compile()
    except Exception as exc:
        raise AssetError(f"cannot compile the scene from {cfg.sim.xml_path}: {exc}") from None
    return model, index_model(model, cfg)


def index_model(model: mujoco.MjModel, cfg: EnvCfg) -> ModelIndex:
    """Resolve geom/site/sensor ids by name."""
    gid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    sadr = lambda n: int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, n)])  # noqa: E731
    stairs = [gid(f"stair_{k}") for k in range(cfg.stairs.max_steps)] + [gid("platform")]
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, cfg.lidar.site_name)
    if site < 0:
        raise AssetError(f"robot description has no site {cfg.lidar.site_name!r} for the LiDAR")
    foot_ids = np.array([gid(f) for f in FOOT_NAMES])
    if (foot_ids < 0).any():
        raise AssetError(f"robot description lacks foot geoms {list(FOOT_NAMES)}")
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key < 0:
        raise AssetError("robot description lacks the 'home' keyframe")
    trunk, head, thigh = gid("base_collision"), gid("head_sphere_collision"), gid("FR_thigh_collision")
    if trunk < 0 or head < 0 or thigh < 0:
        raise AssetError("robot description lacks the trunk box 'base_collision', the head sphere "
                         "'head_sphere_collision' or the thigh box 'FR_thigh_collision'")
    return ModelIndex(
        stair_geom_ids=np.array(stairs),
        floor_geom_id=gid("floor"),
        lidar_site_id=site,
        base_body_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base"),
        foot_geom_ids=foot_ids,
        foot_force_adr=np.array([sadr(f"{f}_contact") + 1 for f in FOOT_NAMES]),
        foot_found_adr=np.array([sadr(f"{f}_contact") for f in FOOT_NAMES]),
        foot_pos_adr=np.array([sadr(f"{f}_pos") for f in FOOT_NAMES]),
        foot_vel_adr=np.array([sadr(f"{f}_vel") for f in FOOT_NAMES]),
        foot_radius_m=float(model.geom_size[foot_ids[0], 0]),
        fall_found_adr=np.array([sadr(f"{b}_contact") for b in cfg.termination.fall_contact_bodies]),
        calf_found_adr=np.array([sadr(f"{g}_contact") for g in CALF_GEOMS]),
        penalised_found_adr=np.array([sadr(f"{g}_contact") for g in cfg.termination.penalised_contacts], dtype=int),
        default_qpos=model.key_qpos[key].copy(),
        trunk_bottom_corners_b=box_bottom_corners(model.geom_pos[trunk], model.geom_quat[trunk], model.geom_size[trunk]),
        head_sphere_b=model.geom_pos[head].copy(), head_sphere_radius_m=float(model.geom_size[head, 0]),
        knee_pos_adr=np.array([sadr(f"{leg}_knee_pos") for leg in LEG_NAMES]),
        knee_radius_m=float(model.geom_size[thigh, 2]),
        joint_range_rad=np.array([model.jnt_range[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
                                  for j in JOINT_NAMES]),
    )


def box_bottom_corners(pos: np.ndarray, quat: np.ndarray, half_size: np.ndarray) -> np.ndarray:
    """(4, 3) the bottom face's corners of a box geom (its body frame): front right, front left, rear right, rear
    left, for a box at ``pos`` with orientation ``quat`` (w, x, y, z) and half sizes ``half_size``."""
    sx, sy, sz = (float(v) for v in half_size[:3])
    local = np.array([[sx, -sy, -sz], [sx, sy, -sz], [-sx, -sy, -sz], [-sx, sy, -sz]])
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, dtype=np.float64))
    return local @ rot.reshape(3, 3).T + np.asarray(pos, dtype=np.float64)


def write_stairs(model_fields: dict[str, np.ndarray], idx: ModelIndex, geom: StairGeometry, max_steps: int) -> None:
    """Write a tile's boxes into (per-env or shared) model arrays in place: geom_pos/size/rbound/aabb.

    ``model_fields`` maps field name -> array indexed [geom, ...] (a view of one env's expanded fields or
    of an MjModel). Bounding data must follow the sizes, or collision culling misses contacts.
    """
    pos, half = box_layout(geom, max_steps)
    ids = idx.stair_geom_ids
    model_fields["geom_pos"][ids] = pos
    model_fields["geom_size"][ids] = half
    model_fields["geom_rbound"][ids] = np.linalg.norm(half, axis=1)
    aabb = model_fields["geom_aabb"]
    aabb[ids, :3] = 0.0  # box aabb is centred in the geom frame
    aabb[ids, 3:] = half
