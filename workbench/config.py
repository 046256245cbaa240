"""Configuration dataclasses, one per concern. Units are in the field names or docstrings.

Data flow: ``StairsCfg`` (terrain) -> ``SimCfg`` (physics) -> ``LidarCfg``/``ReferenceCfg`` (sensors)
-> ``ObsCfg`` (observations) -> policy -> actions (``ActionCfg``) -> physics. ``RewardCfg``,
``TerminationCfg`` and ``CommandCfg`` define the MDP; ``EnvCfg`` bundles everything.

All dataclasses are plain stdlib dataclasses so that ``dataclasses.asdict`` gives the JSON saved beside
every checkpoint, and ``env_cfg_from_dict`` rebuilds them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
GO2_XML = ASSETS_DIR / "go2" / "go2.xml"

LEG_NAMES: tuple[str, ...] = ("FR", "FL", "RR", "RL")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{part}_joint" for leg in LEG_NAMES for part in ("hip", "thigh", "calf"))
FOOT_NAMES: tuple[str, ...] = tuple(f"{leg}_foot" for leg in LEG_NAMES)
THIGH_BODIES: tuple[str, ...] = tuple(f"{leg}_thigh" for leg in LEG_NAMES)

# Default joint pose (rad), Unitree order FR, FL, RR, RL x (hip, thigh, calf): the Isaac Lab Go2 default.
DEFAULT_JOINT_POS: tuple[float, ...] = (
    -0.1, 0.8, -1.5,
    0.1, 0.8, -1.5,
    -0.1, 1.0, -1.5,
    0.1, 1.0, -1.5,
)

TASKS: tuple[str, ...] = ("stair-ascend", "stair-descend", "flat")

JUDGE_FALL_CONTACTS: tuple[str, ...] = ("base",) + THIGH_BODIES
"""The evaluation's fall criterion: a terrain contact of the trunk or head (both on ``base``) or of a thigh fails an
episode. Every evaluation, the browser's Episode panel and ``record`` judge with it, whatever a policy trained with."""

HEAD_GEOMS: tuple[str, ...] = ("head_collision", "head_sphere_collision")
"""The head's two collision shapes (on the ``base`` body, ahead of and below the trunk box ``base_collision``)."""

CONTACT_SETTINGS: dict[str, dict[str, Any]] = {
    "description": {"cone": "elliptic", "impratio": 100.0, "foot_condim": 6},
    "pyramidal": {"cone": "pyramidal", "impratio": 100.0, "foot_condim": 3},
    "pyramidal-impratio1": {"cone": "pyramidal", "impratio": 1.0, "foot_condim": 3},
    "elliptic-condim3": {"cone": "elliptic", "impratio": 100.0, "foot_condim": 3},
}
"""Named contact models (``SimCfg.contacts``, ``eval --contacts``). ``description``: the Go2 description's (MuJoCo
Menagerie: elliptic friction cone, impratio 100, foot spheres condim 6), the default. ``pyramidal``: the cheaper
pyramidal cone with foot condim 3, on which feet creep (about 19 mm in 2 s of standing, against 1.5 mm); the
policies shipped before the description's contacts became the default trained on it. ``pyramidal-impratio1``:
MuJoCo's default impratio, with which the soft feet slip in stance. ``elliptic-condim3``: the cone alone."""

LEGACY_CONTACTS = "pyramidal"
"""The contacts of a run whose config predates ``SimCfg.contacts`` (the MJCF then had the pyramidal cone)."""

# The paper's difficulty groups: step-height ranges in metres (§III-A).
DIFFICULTY_GROUPS: dict[str, tuple[float, float]] = {
    "flat": (0.0, 0.0),
    "tiny": (0.02, 0.06),
    "medium": (0.05, 0.15),
    "hard": (0.10, 0.25),
}


@dataclass
class StairsCfg:
    """Geometry of one stair tile. The tile is centred at the origin of its env, x along the stairs."""

    tile_length_m: float = 8.0
    """Tile extent along x; leaving ``|x| > tile_length_m / 2`` counts as ``reached_tile_edge``."""
    tile_width_m: float = 4.0
    """Tile extent along y (also the stair width unless ``stair_width_m`` is smaller)."""
    stair_width_m: float = 4.0
    """Width of every step (y extent), centred on y = 0."""
    num_steps: int = 8
    """Number of rising steps between the lower floor and the upper platform."""
    max_steps: int = 16
    """Geom slots reserved per tile: live edits may change ``num_steps`` up to this without recompiling."""
    tread_m: float = 0.30
    """Depth of one step along x."""
    step_height_m: float = 0.10
    """Rise of one step; overridden per tile by the difficulty group."""
    stairs_start_x_m: float = -1.2
    """x of the first riser. The robot spawns ``spawn_gap_m`` before it (ascend) or after the top (descend)."""
    spawn_gap_m: float = 1.8
    """Flat distance between the spawn point and the first riser (ascend) / the top edge (descend)."""
    max_step_height_m: float = 0.30
    """Upper bound accepted for a step: taller than the Go2's hip height can face (about 0.32 m standing)."""


@dataclass
class SimCfg:
    """Physics settings. The MJCF sets the contact model; these are the knobs the env owns."""

    physics_dt_s: float = 0.005
    decimation: int = 4
    """Physics steps per policy step: 4 x 5 ms = 20 ms, i.e. a 50 Hz policy."""
    num_threads: int = 2
    """Threads of the ``mujoco.batch.Batch`` pool (simulation and ray casting run in C on them)."""
    episode_length_s: float = 20.0
    xml_path: str = str(GO2_XML)
    contacts: str = "description"
    """Named contact model (``CONTACT_SETTINGS``): friction cone, impratio and foot condim. ``go2-workbench bench sim``
    measures the stance slip and speed of each; ``eval --contacts NAME`` judges a policy under another."""
    contact_cone: str | None = None
    """Friction cone override, "pyramidal" or "elliptic", on top of ``contacts``; ``None`` keeps the setting's."""
    contact_impratio: float | None = None
    """Frictional-to-normal impedance ratio override on top of ``contacts``; ``None`` keeps the setting's."""
    foot_condim: int | None = None
    """Foot contact dimensionality override (3 sliding, 4 + torsional, 6 + rolling); ``None`` keeps the setting's."""

    def contact_model(self) -> dict[str, Any]:
        """The resolved cone / impratio / foot condim; ``ValueError`` for an unknown setting name."""
        if self.contacts not in CONTACT_SETTINGS:
            raise ValueError(f"sim.contacts must be one of {list(CONTACT_SETTINGS)}, got {self.contacts!r}")
        model = dict(CONTACT_SETTINGS[self.contacts])
        for key, value in (("cone", self.contact_cone), ("impratio", self.contact_impratio),
                           ("foot_condim", self.foot_condim)):
            if value is not None:
                model[key] = value
        return model


@dataclass
class LidarCfg:
    """Body-mounted Mid-360 subset: 12 azimuths x 8 elevations, all in the sensor (site) frame.

    The Mid-360 covers 360 deg x (-7 deg .. +52 deg) in its own frame. Mounted 60 deg nose-down on the
    Go2's head, the part of that field facing the walking direction looks at the ground from about
    8 deg to 67 deg below the horizon. We take the 12 azimuths in ``[-azimuth_half_deg, +azimuth_half_deg]``
    around the sensor's forward axis and 8 elevations evenly spread over the full vertical field.
    """

    num_azimuth: int = 12
    num_elevation: int = 8
    azimuth_half_deg: float = 40.0
    elevation_min_deg: float = -7.0
    elevation_max_deg: float = 52.0
    max_range_m: float = 4.0
    """Rays that hit nothing within this range report the point at ``max_range_m`` along the ray."""
    site_name: str = "lidar"
    caster: str = "stairs"
    """"stairs": closed-form cast against the stair tile (exact, cheap); "mujoco": ``Batch.ray`` against the
    terrain geoms (any terrain). Both give the same hits on stair tiles (tests/test_sim.py checks it)."""

    @property
    def num_rays(self) -> int:
        return self.num_azimuth * self.num_elevation


@dataclass
class ReferenceCfg:
    """Reference ("complete terrain") cloud: a 12 x 8 grid of terrain heights around and ahead of the robot.

    Grid points are laid out in the robot's yaw frame; each point is (x, y, terrain height) transformed to
    the base frame, the same format as the LiDAR cloud.
    """

    num_x: int = 12
    num_y: int = 8
    x_min_m: float = -0.25
    x_max_m: float = 1.40
    y_half_m: float = 0.35


@dataclass
class ObsCfg:
    """Observation noise (uniform, +-value) and masking. Noise is off by default."""

    noise: bool = False
    ang_vel_noise: float = 0.2
    gravity_noise: float = 0.05
    joint_pos_noise: float = 0.01
    joint_vel_noise: float = 1.5
    pointcloud_noise_m: float = 0.02
    mask_pc: bool = False
    """Zero the cloud the policy sees (``policy_pc``): the paper's "blind PC" ablation."""
    descent_route_lead_m: float = 100.0
    """How far before a descent's top edge (m, along the tile) the privileged ``descending`` group turns 1, the
    route of a two-teacher distillation (``distill --descent-teacher``). The default covers the whole tile, so the
    descent teacher also labels the walk to the edge; 0.5 leaves the walk on the upper platform, which looks like any
    flat walk, to the teacher of flat ground and ascents."""


@dataclass
class ActionCfg:
    """Actions -> joint targets: target = clamp(default pose + scale * clip(action, +-clip), joint range) (rad).

    The clamp to each joint's range (``model.jnt_range``, the MJCF's) is part of the policy's contract: the env applies
    it, and a robot's joint controller must too. ``RewardCfg.joint_target_excess`` charges what is asked beyond it."""

    scale: float = 0.25
    """Joint target = default pose + scale * action (rad); the Isaac Lab Go2 value."""
    clip: float = 10.0


@dataclass
class CommandCfg:
    """Forward-speed command with heading hold (the robot is told to keep facing along the stairs)."""

    vx_min_mps: float = 0.3
    vx_max_mps: float = 0.7
    vx_limit_mps: float = 1.0
    """The command curriculum widens [vx_min, vx_max] towards [0, vx_limit]."""
    fixed_vx_mps: float | None = None
    """If set, every episode uses this forward command (evaluation uses 0.5 m/s)."""
    stair_vx_min_mps: float = 0.5
    """Sampled commands on stair tiles are at least this (the paper evaluates at 0.5 m/s): the curriculum's slow
    commands are for flat tiles, where standing still and walking slowly are skills too. A staircase walked at
    0.1 m/s cannot be crossed in an episode, so it would neither teach climbing nor promote the level."""
    heading_stiffness: float = 1.0
    """Yaw-rate command = stiffness * heading error (rad/s per rad), clipped to +-``yaw_rate_limit_radps``. Isaac Lab
    uses 0.5, with which a policy with a slight turning bias drifted 20 degrees off the stairs' axis in 8 s."""
    yaw_rate_limit_radps: float = 1.0
    """Largest yaw-rate command of the heading hold (rad/s)."""


@dataclass
class RewardCfg:
    """Reward weights (per second: each term is multiplied by the policy dt, as Isaac Lab does).

    Start: Isaac Lab Go2 rough-terrain terms. ``lin_vel_z`` is -0.5, not -2: at -2 the vertical motion of
    climbing makes stair progress net-negative (the known "policy only descends" failure).
    """

    track_lin_vel_xy: float = 1.5
    track_ang_vel_z: float = 0.5
    """Isaac Lab uses 0.75. The heading-hold yaw command is near 0, so a robot that stands earns almost all of it:
    measured (``go2-workbench rewards``), standing paid 0.88/s of which 0.73/s was yaw tracking, against 0.85-1.1/s
    for a teacher walking medium and hard stairs, i.e. standing at a riser paid as well as climbing."""
    tracking_std: float = 0.35
    """Width of the tracking kernels (m/s for xy, rad/s for yaw). Isaac Lab uses 0.5; at 0.5 a policy ran 0.2 m/s
    over its command and ignored yaw-rate commands of 0.2 rad/s at a cost of under 15 % of the tracking reward."""
    lin_vel_z: float = -0.5
    ang_vel_xy: float = -0.05
    joint_torques: float = -2e-4
    joint_acc: float = -2.5e-7
    action_rate: float = -0.01
    feet_air_time: float = 0.1
    feet_air_time_threshold_s: float = 0.3
    foot_clearance: float = 0.0
    """Per metre of swing-height shortfall (see ``rewards.foot_clearance``); 0 (default) disables it. At -1 a
    fine-tuned policy kept its 1-2 cm swings and stubbed 2 cm risers; at -4 (all feet, stance included) it
    collapsed to standing within 600 iterations. ``foot_lift`` replaces it."""
    foot_lift: float = 0.25
    """Bonus per second per swinging foot at full height (see ``rewards.foot_lift``): pays for lifting a moving
    foot up to ``foot_clearance_target_m``, so walking with high swings beats both dragging feet and standing. At
    0.5 (about two thirds of the tracking reward for a trot) a fine-tuned policy pranced and ran 0.9 m/s at a
    0.5 m/s command; the shipped default was trained at 0.25."""
    foot_lift_max_air_time_s: float = 0.5
    """``foot_lift`` pays only during the first this-many seconds of a swing: a foot held up (a three-legged gait)
    stops earning, so the bonus pays for steps, not for a raised leg carried along by the body."""
    foot_clearance_target_m: float = 0.08
    """Swing height (m above the terrain under the foot) at which ``foot_lift`` pays in full; with
    ``foot_lift_lookahead_m`` it is the least target."""
    foot_lift_lookahead_m: float = 0.3
    """0: the target is ``foot_clearance_target_m``. > 0 (default 0.3): the target follows the terrain ahead: the highest rise of the
    terrain within this distance ahead of the foot (along the robot's heading) plus ``foot_lift_margin_m``, at least
    ``foot_clearance_target_m`` (the published recipes target 10 cm or more above the terrain; a bonus that saturates
    at 8 cm pays nothing for the height a 20 cm riser needs)."""
    foot_lift_margin_m: float = 0.05
    foot_clearance_speed_gain: float = 4.0
    """tanh gain on the foot's horizontal speed (1/(m/s)): a foot moving at >= 0.5 m/s counts (almost) fully, so
    the bonus does not pay for walking faster than commanded."""
    undesired_contacts: float = -1.0
    """Calf (shin) contacts with the terrain: allowed, but discouraged."""
    body_contacts: float = -2.5
    """Per second per touching part of ``TerminationCfg.penalised_contacts`` (head, thighs when training soft): 0.2 s
    of a head on a riser costs as much as a fall's income lost, yet the episode goes on and teaches what comes next.
    Nothing is charged where nothing is penalised (strict termination)."""
    body_contact_onsets: float = 0.0
    """Per contact of a part of ``TerminationCfg.penalised_contacts``, paid once when it begins. The judge fails an
    episode on any head or thigh contact, however short, while ``body_contacts`` charges a 20 ms graze 0.05 at -2.5/s:
    this charge prices each contact as the judge does. 0 (default): off."""
    heading_error: float = -1.0
    """Per second per rad² of heading error (``rewards.heading_error``). 0 leaves heading to the yaw-rate tracking
    term; with that term at 0.25 a fine-tuned teacher learnt to turn off the stairs and walk to the tile's side edge (a
    body-frame velocity is tracked whatever the direction)."""
    body_clearance: float = -10.0
    """Per second per metre of clearance shortfall of the trunk box's bottom corners and the head sphere
    (``rewards.body_clearance``); 0: off. Without it, from 20 cm the teacher (soft head contacts in training) failed the
    judge on its head sphere after one or two steps, pitched 9-11 degrees on a flight that rises at about 35."""
    body_clearance_margin_m: float = 0.09
    """Clearance (m) above the terrain under each point below which ``body_clearance`` charges."""
    knee_clearance: float = 0.0
    """Per second per metre of clearance shortfall of the four knees (the thigh box's lower end) over the terrain
    under them and up to ``knee_footprint_m`` ahead of and behind them (``rewards.knee_clearance``). 0 (default): off.
    On 19-23 cm flights teacher-margin and its students fail with a front thigh lying on the last riser's nosing."""
    knee_clearance_margin_m: float = 0.03
    """Clearance (m) of a knee's underside below which ``knee_clearance`` charges."""
    knee_footprint_m: float = 0.04
    """How far (m) ahead of and behind the knee, along the heading, the terrain counts as under it: a knee just short
    of a riser is over its nosing."""
    base_height_low: float = -30.0
    """Per second per metre by which the base is below ``base_height_target_m`` above the terrain under its centre
    (``rewards.base_height_low``); 0: off. It keeps a climbing trunk from sinking onto the nosings."""
    base_height_target_m: float = 0.25
    """Base height (m above the terrain under the base's centre) below which ``base_height_low`` charges."""
    pitch_to_slope: float = -10.0
    """Per second per rad² of the trunk's pitch away from the terrain's slope along its track (``rewards.pitch_to_slope``);
    0: off. Without it, climbing 22 cm risers on 0.30 m treads (36.3 degrees) the teacher pitches about 23 degrees, and
    at the last riser its head sphere, 0.29 m ahead of the base, meets the top tread: each 7 degrees more raises it
    by about 4 cm."""
    slope_fit_behind_m: float = 0.3
    """How far behind the base (m, along the heading) the terrain line of ``pitch_to_slope`` starts."""
    slope_fit_ahead_m: float = 0.45
    """How far ahead of the base (m) it ends: past the head (0.34 m ahead), so the slope leads the trunk."""
    flat_orientation: float = 0.0
    """Per second of squared body tilt (gravity off the body z-axis). 0 (default): a trunk held level on a 35-degree
    flight brings the head onto the next tread; ``pitch_to_slope`` asks for the terrain's pitch instead."""
    termination: float = -1.0
    """Paid once per fall. At -2 the falls of a robot still learning hard stairs (0.47 per episode, -0.35/s) made
    standing pay more than climbing there; the teachers that climbed 20 cm risers trained at -1."""
    stumble: float = -0.5
    joint_target_excess: float = -1.0
    """Per second per rad by which the joint targets (default pose + scale * action) lie outside the joint ranges,
    summed over the 12 joints (``rewards.joint_target_excess``). The env clamps targets to the ranges either way, so
    the charge costs no motion: it teaches the policy to command only what the joints can reach."""


@dataclass
class TerminationCfg:
    min_base_height_m: float = 0.12
    """Fall if the base is lower than this above the terrain under it."""
    max_tilt_rad: float = 1.0
    """Fall if the body z-axis tilts more than this from vertical."""
    fall_contact_bodies: tuple[str, ...] = JUDGE_FALL_CONTACTS
    """Bodies or collision geoms whose terrain contact ends an episode as a fall. Default: the judge's (trunk/head,
    both on ``base``, or a thigh). Training soft (``SOFT_CONTACTS``) ends it on the trunk box ``base_collision`` only."""
    penalised_contacts: tuple[str, ...] = ()
    """Bodies or collision geoms whose terrain contact costs ``RewardCfg.body_contacts`` instead of ending the episode
    (the head's shapes and the thighs when training soft)."""


TRAINING_CONTACTS: dict[str, dict[str, tuple[str, ...]]] = {
    "strict": {"fall_contact_bodies": JUDGE_FALL_CONTACTS, "penalised_contacts": ()},
    "soft": {"fall_contact_bodies": ("base_collision",), "penalised_contacts": HEAD_GEOMS + THIGH_BODIES},
    "soft-head": {"fall_contact_bodies": ("base_collision",) + THIGH_BODIES, "penalised_contacts": HEAD_GEOMS},
}
"""Contact rules a run can train with (``train --train-contacts NAME``; ``TerminationCfg`` fields). ``strict``: the
judge's (``JUDGE_FALL_CONTACTS``). ``soft``: train soft, judge strict: a head or thigh contact costs
``RewardCfg.body_contacts`` and only the trunk box ends the episode (as the published Go2 stair recipes). ``soft-head``:
the thighs end it again, the head is still charged: a thigh grazing a tread edge costs a charge of a few hundredths,
which the judge counts as a fall. Evaluation always keeps ``JUDGE_FALL_CONTACTS``."""
SOFT_CONTACTS = TRAINING_CONTACTS["soft"]

JUDGES: dict[str, dict[str, Any]] = {
    "strict": {"fall_contact_bodies": JUDGE_FALL_CONTACTS, "min_base_height_m": TerminationCfg.min_base_height_m,
               "max_tilt_rad": TerminationCfg.max_tilt_rad},
    "paper": {"fall_contact_bodies": ("base_collision",), "min_base_height_m": 0.0, "max_tilt_rad": 0.8},
}
"""What an evaluation counts as a fall (``TerminationCfg`` fields; ``eval --judge NAME``). ``strict``, the headline:
a terrain contact of the trunk or head (``base``) or of a thigh, a base within 0.12 m of the terrain, or a tilt over 1
rad. ``paper``, comparable with the paper's Isaac Lab numbers: a contact of the trunk box only, or a tilt over 0.8 rad.
Isaac Lab's Go2 stair tasks end an episode on ``base_contact`` (over 1 N on the ``base`` body, whose one collision
shape is the trunk box: the Go2 URDF's head is on the separate ``Head_upper`` / ``Head_lower`` links) and the paper's
task configs add ``bad_orientation`` at 0.8 rad; neither has a height floor. Here any trunk-box contact counts, with
no 1 N threshold (NOTES.md, "The paper's judge")."""


@dataclass
class OutcomeCfg:
    """The paper's per-episode success criteria, equations (1)-(3)."""

    progress_min_m: float = 1.5
    """``progress_ok``: the base moved at least this far (horizontally) from the spawn point."""
    height_fraction: float = 0.8
    """``H_target`` = this fraction of the tile's stair height (num_steps * step height)."""
    stumble_force_ratio: float = 5.0
    """A stumble: a foot whose horizontal contact force exceeds this times its vertical force..."""
    stumble_min_force_n: float = 5.0
    """...while its total contact force exceeds this (ignores grazing contacts)."""


@dataclass
class RandomizationCfg:
    """Domain randomisation, off by default."""

    enabled: bool = False
    """Foot friction and added base mass, drawn per episode."""
    friction_range: tuple[float, float] = (0.5, 1.25)
    added_base_mass_kg: tuple[float, float] = (-1.0, 2.0)
    contact_models: tuple[str, ...] = ()
    """Named contact models (``CONTACT_SETTINGS``) each episode draws one of, uniformly over the entries (a name
    listed twice is drawn twice as often), in place of ``SimCfg.contacts`` (independent of ``enabled``;
    ``train --mix-contacts``): a policy that meets more than one contact model in training. Empty: every episode has ``SimCfg``'s. Evaluation and ``serve`` never mix."""

    def off(self) -> None:
        """No randomisation (evaluation, the live workbench): every episode has the configured physics."""
        self.enabled = False
        self.contact_models = ()


@dataclass
class TerrainCurriculumCfg:
    """Per-env terrain levels over the paper's groups; see ``workbench.train.curriculum``."""

    enabled: bool = True
    levels: tuple[str, ...] = ("flat", "tiny", "tiny", "tiny", "medium", "medium", "medium", "hard", "hard", "hard")
    """Level -> group. Within a group the step height is interpolated by the level's rank inside the group."""
    max_level: int = 9
    min_level: int = 0
    """Lowest level used (e.g. 1 keeps every tile a staircase; each tile still has flat ground around it)."""
    init_max_level: int = 1
    tasks: tuple[str, ...] = ("stair-ascend", "stair-descend")
    stair_width_range_m: tuple[float, float] = (1.0, 4.0)
    """Each training tile's flight width (m) is drawn uniformly from this range (at most the tile's width), so a policy
    meets narrow flights whose sides it can walk off; the protocol's tiles keep ``StairsCfg.stair_width_m``."""


@dataclass
class EnvCfg:
    num_envs: int = 64
    seed: int = 0
    task: str = "stair-ascend"
    """Default task for envs when the terrain curriculum is off: 'stair-ascend', 'stair-descend' or 'flat'."""
    difficulty: str = "tiny"
    """Default difficulty group when the terrain curriculum is off."""
    stairs: StairsCfg = field(default_factory=StairsCfg)
    sim: SimCfg = field(default_factory=SimCfg)
    lidar: LidarCfg = field(default_factory=LidarCfg)
    reference: ReferenceCfg = field(default_factory=ReferenceCfg)
    obs: ObsCfg = field(default_factory=ObsCfg)
    action: ActionCfg = field(default_factory=ActionCfg)
    command: CommandCfg = field(default_factory=CommandCfg)
    reward: RewardCfg = field(default_factory=RewardCfg)
    termination: TerminationCfg = field(default_factory=TerminationCfg)
    outcome: OutcomeCfg = field(default_factory=OutcomeCfg)
    randomization: RandomizationCfg = field(default_factory=RandomizationCfg)
    curriculum: TerrainCurriculumCfg = field(default_factory=lambda: TerrainCurriculumCfg(enabled=False))
    pc_blend: float = 1.0
    """Probability that an env's episode feeds the LiDAR cloud (else the reference) to ``policy_pc``."""


def judged(cfg: EnvCfg) -> EnvCfg:
    """``cfg`` set to end episodes as the judge does (``JUDGE_FALL_CONTACTS``), whatever a policy trained with: the
    evaluation, ``record`` and the browser's Episode panel all use it. Returns ``cfg``."""
    cfg.termination.fall_contact_bodies = JUDGE_FALL_CONTACTS
    return cfg


def _from_dict(cls: type, data: dict[str, Any]) -> Any:
    kwargs = {}
    hints = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in data.items():
        if key not in hints:
            raise ValueError(f"unknown config key {cls.__name__}.{key}")
        default = getattr(cls(), key) if hints[key].default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            value = _from_dict(type(default), value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def env_cfg_from_dict(data: dict[str, Any]) -> EnvCfg:
    """Rebuild an ``EnvCfg`` from ``dataclasses.asdict`` output (as saved in a run's config.json).

    A config without ``sim.contacts`` predates the named contact models; its run trained with the MJCF's contacts of the
    time (``LEGACY_CONTACTS``), which it keeps. A run records the absolute path of its MJCF. When that file is gone but the path is the shipped description of
    another checkout (``.../assets/go2/go2.xml``, e.g. a checkpoint trained in a clone elsewhere), this checkout's
    copy is used.
    """
    sim = data.get("sim")
    if isinstance(sim, dict) and "contacts" not in sim:
        # Written before contact models were named: its run used the MJCF's contacts of the time, the pyramidal cone.
        data = {**data, "sim": {**sim, "contacts": LEGACY_CONTACTS}}
    cfg = _from_dict(EnvCfg, data)
    saved = Path(cfg.sim.xml_path)
    if not saved.is_file() and saved.parts[-3:] == GO2_XML.parts[-3:]:
        cfg.sim.xml_path = str(GO2_XML)
    return cfg
