"""MoveBench's pick task: one task class, ten motion regimes (SPEC §6, §9).

The ten ``MoveBench-{regime}-v1`` ids differ only in the ``regime`` keyword (see
``movebench.envs.motion.REGIMES``); they are registered at the bottom of this module.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from scipy.spatial.transform import Rotation
from transforms3d.euler import euler2quat

from movebench.envs.constants import ENV_SUFFIXES, MAX_EPISODE_STEPS, TOOL_DOWN_ROTATION
from movebench.envs.motion import REGIMES, Region, Track, sample_track
from movebench.envs.objects import OBJECTS, ObjectSpec, build_actor, instruction
from movebench.robot.agent import REST_QPOS, XARM6_UID
from movebench.robot.kinematics import BASE_POSITION_M

DEFAULT_ROBOT_UID = XARM6_UID
"""Robot used unless ``robot_uids`` says otherwise ("panda" also works)."""
ROBOT_BASE_POSITION_M = tuple(BASE_POSITION_M)
"""Robot base in the world frame (m): ManiSkill's table-scene base (-0.615, 0, 0), SPEC §6;
the same constant Pinocchio's model uses (movebench.robot.kinematics)."""
LIFT_SUCCESS_M = 0.03
"""Success needs the grasped object >= 30 mm above its initial height (SPEC §6)."""

TABLE_REGION = Region(x_min_m=-0.20, x_max_m=0.02, y_min_m=-0.18, y_max_m=0.18)
"""Where the object's centre may go (m); it reflects at the edges (movebench.envs.motion).

Far corner 0.66 m from the xArm6 base: inside its ~0.75 m top-down reach at table
height, with margin (docs/movebench.md).
"""
SPAWN_CENTER_M = (-0.09, 0.0)
SPAWN_HALF_SIZE_M = 0.06
"""Square (m) the object passes at ``SPAWN_LEAD_S`` (starts in for Static/Teleport)."""
SPAWN_LEAD_S = 2.5
"""Moving objects start upstream so they cross the spawn square after this time (s)."""
PARK_POSITION_M = (3.0, 3.0, 0.5)
"""Where the eight objects not used in an episode wait (far off the table, kinematic)."""

_FINGER_REACH_M = 0.10
"""Bound (m) on the distance from the TCP to any finger-pad point (pads: 43 mm off the
axis, 30 mm above to 10 mm below the TCP, 20 mm wide; docs/robot.md), with margin."""


class MoveBenchPickEnv(BaseEnv):
    """**Task Description:**
    Pick up one object from the table with the xArm6 while the object moves by the
    environment's motion regime (``regime``, one of ``movebench.envs.motion.REGIMES``). The
    language instruction is ``"Pick up the {name}."`` (``env.unwrapped.instruction``
    and ``info["instruction"]`` after reset).

    **Randomizations:**
    - the object is drawn uniformly from the nine-item pool (``movebench.envs.objects``)
    - its yaw is uniform in [-pi, pi); it rests flat on the table
    - its planar position: the point it passes after ``SPAWN_LEAD_S`` (or starts at,
      for Static/Teleport) is uniform in the spawn square centred at
      ``SPAWN_CENTER_M`` with half size ``SPAWN_HALF_SIZE_M``
    - the regime's motion parameters (speed, heading, acceleration, schedules, jumps)
    - the robot's rest joint state gets uniform noise of ``robot_init_qpos_noise`` rad

    All draws come from one per-episode ``motion_seed`` taken from ManiSkill's
    episode RNG, so ``reset(seed=s)`` is reproducible and the state dict carries it.

    **Motion:**
    While free, the object is a kinematic body moved along a precomputed track every
    physics substep (reflecting at ``TABLE_REGION``'s edges); teleports use
    ``set_pose`` and read zero velocity. When both finger pads grasp it, it becomes
    dynamic with its current velocity and is no longer driven for the episode.

    **Success Conditions:**
    - the object is grasped (contact on both pads) **and** its centre is at least
      ``LIFT_SUCCESS_M`` (30 mm) above its initial height. Like every ManiSkill task
      the episode terminates on success (wrap with ``ignore_terminations`` to run on).
    """

    SUPPORTED_ROBOTS = [XARM6_UID, "panda"]
    SUPPORTED_REWARD_MODES = ("sparse", "dense", "normalized_dense", "none")
    """Sparse (success) first: it is the default; dense is a reach/grasp/lift shaping."""

    def __init__(
        self,
        *args,
        regime: str = "Static",
        robot_uids: str = DEFAULT_ROBOT_UID,
        robot_init_qpos_noise: float = 0.02,
        camera_size_px: int = 128,
        **kwargs,
    ):
        if regime not in REGIMES:
            raise ValueError(f"regime must be one of {list(REGIMES)}, got {regime!r}")
        if int(camera_size_px) < 16:
            raise ValueError(f"camera_size_px must be an int >= 16 (pixels), got {camera_size_px!r}")
        self.regime = regime
        self.regime_spec = REGIMES[regime]
        self.robot_init_qpos_noise = float(robot_init_qpos_noise)
        self.camera_size_px = int(camera_size_px)
        self.objects: list = []
        self.track: Track | None = None
        self.motion = None
        self.object_spec: ObjectSpec = OBJECTS[0]
        self.instruction: str = instruction(self.object_spec)
        self._motion_seed = -1
        self._object_index = 0
        self._tick = 0
        self._substep = 0
        self._driven = True
        self._yaw_q = np.array([1.0, 0.0, 0.0, 0.0])
        self._initial_height_m = 0.0
        self._release_tick = -1
        self._grasp_cache = None
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    # ------------------------------------------------------------------ config
    @property
    def _default_sensor_configs(self):
        n = self.camera_size_px
        # Static view from across the table, above the object region (SPEC §6 "overhead").
        overhead = sapien_utils.look_at(eye=[0.20, 0.0, 0.50], target=[-0.09, 0.0, 0.0])
        # Wrist camera 12 cm behind the TCP, looking along the tool axis (+z of "tcp").
        wrist_pose = sapien.Pose(p=[0.0, 0.0, -0.12], q=[np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0])
        return [
            CameraConfig("overhead_camera", overhead, n, n, np.deg2rad(60), 0.01, 10),
            CameraConfig("wrist_camera", wrist_pose, n, n, np.deg2rad(80), 0.01, 10,
                         mount=self.agent.tcp),
        ]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=[0.30, 0.42, 0.38], target=[-0.12, 0.0, 0.04])
        return CameraConfig("render_camera", pose, 512, 512, 1.0, 0.01, 10)

    # ------------------------------------------------------------------- scene
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(ROBOT_BASE_POSITION_M)))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()
        self.objects = [
            build_actor(self.scene, spec, name=f"object_{i}", initial_pose=self._park_pose(i))
            for i, spec in enumerate(OBJECTS)
        ]

    @staticmethod
    def _park_pose(i: int) -> sapien.Pose:
        x, y, z = PARK_POSITION_M
        return sapien.Pose(p=[x + 0.3 * i, y, z])

    @property
    def obj(self):
        """The episode's object (ManiSkill ``Actor``)."""
        return self.objects[self._object_index]

    @property
    def _obj_body(self):
        return self.obj._bodies[0]

    # ----------------------------------------------------------------- episode
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        if self.num_envs != 1:
            raise NotImplementedError("MoveBench runs one env per process (CPU backend)")
        self.table_scene.initialize(env_idx)
        if self.robot_uids != "panda":  # TableSceneBuilder only resets its own robots
            rng = self._batched_episode_rng[0]
            qpos = REST_QPOS + rng.uniform(-1, 1, len(REST_QPOS)) * self.robot_init_qpos_noise
            qpos[-2:] = REST_QPOS[-2:]
            self.agent.reset(torch.as_tensor(qpos, dtype=torch.float32))
            self.agent.robot.set_pose(sapien.Pose(p=list(ROBOT_BASE_POSITION_M)))
        seed = int(self._batched_episode_rng[0].randint(0, 2**24))
        index = options.get("object_index") if options else None
        if options and "object_name" in options:
            names = [o.name for o in OBJECTS]
            if options["object_name"] not in names:
                raise ValueError(f"options['object_name'] must be one of {names}")
            index = names.index(options["object_name"])
        self._configure_episode(seed, index)
        self._tick, self._substep, self._driven, self._release_tick = 0, 0, True, -1
        self._grasp_cache = None
        self._place_objects()

    def _configure_episode(self, motion_seed: int, object_index: int | None = None) -> None:
        """Derive object, yaw and motion track from ``motion_seed`` (pure of the seed)."""
        gen = np.random.default_rng(motion_seed)
        drawn = int(gen.integers(len(OBJECTS)))
        self._object_index = drawn if object_index is None else int(object_index)
        if not 0 <= self._object_index < len(OBJECTS):
            raise ValueError(f"object_index must be in [0, {len(OBJECTS)}), got {object_index}")
        yaw = float(gen.uniform(-np.pi, np.pi))
        anchor = gen.uniform(np.subtract(SPAWN_CENTER_M, SPAWN_HALF_SIZE_M),
                             np.add(SPAWN_CENTER_M, SPAWN_HALF_SIZE_M))
        self.motion, self.track = sample_track(
            self.regime_spec, gen, anchor, TABLE_REGION,
            n_ticks=MAX_EPISODE_STEPS, substeps=self._sim_steps_per_control,
            dt_s=self.control_timestep, lead_s=SPAWN_LEAD_S,
        )
        self._motion_seed = int(motion_seed)
        self._yaw_q = np.asarray(euler2quat(0.0, 0.0, yaw))
        self.object_spec = OBJECTS[self._object_index]
        self.instruction = instruction(self.object_spec)
        self._initial_height_m = self.object_spec.rest_height_m

    def _object_pose(self, xy) -> sapien.Pose:
        return sapien.Pose(p=[float(xy[0]), float(xy[1]), self._initial_height_m], q=self._yaw_q)

    def _place_objects(self) -> None:
        """Park every object kinematic; put the episode's one at the track start."""
        for i, actor in enumerate(self.objects):
            body = actor._bodies[0]
            body.kinematic = True  # reset does not restore the flag (SPEC §9)
            if i != self._object_index:
                actor.set_pose(self._park_pose(i))
                body.kinematic_target = self._park_pose(i)
        start = self._object_pose(self.track.position_m[0])
        self.obj.set_pose(start)
        self._obj_body.kinematic_target = start

    # -------------------------------------------------------------------- step
    def _before_simulation_step(self):
        if not self._driven:
            return
        i = min(self.track.index(self._tick, self._substep), len(self.track.position_m) - 1)
        pose = self._object_pose(self.track.position_m[i])
        body = self._obj_body
        if self.track.jump[i]:
            self.obj.set_pose(pose)
        if body.kinematic:  # guard: writing a target to a dynamic body is an error
            # also on a jump: a stale pending target would undo the set_pose (SPEC §9)
            body.kinematic_target = pose
        self._substep += 1

    def _after_control_step(self):
        self._tick += 1
        self._substep = 0
        self._grasp_cache = None
        if self._driven and bool(self.object_grasped()[0]):
            self._release()

    def object_grasped(self) -> torch.Tensor:
        """``agent.is_grasping(obj)``, (1,) bool, computed at most once per control step.

        The contact query is the most expensive part of a step (~45 % measured), so it
        is skipped when the object is too far from the TCP for any finger to touch it:
        every pad point lies within ``_FINGER_REACH_M`` of the TCP.
        """
        if self._grasp_cache is None:
            gap = torch.linalg.norm(self.obj.pose.p - self.agent.tcp_pose.p, dim=1)
            reach = _FINGER_REACH_M + float(np.linalg.norm(self.object_spec.half_extents_m))
            if bool((gap > reach).all()):
                self._grasp_cache = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
            else:
                self._grasp_cache = self.agent.is_grasping(self.obj)
        return self._grasp_cache

    def _release(self) -> None:
        """Hand the object to physics: dynamic, with the velocity it had (SPEC §9)."""
        i = min(self.track.index(self._tick - 1, self.track.substeps - 1), len(self.track.position_m) - 1)
        v = self.track.rule_velocity_mps[i]
        body = self._obj_body
        body.kinematic = False
        body.linear_velocity = [float(v[0]), float(v[1]), 0.0]
        self._driven = False
        self._release_tick = self._tick

    # ---------------------------------------------------------------- evaluate
    def evaluate(self) -> dict:
        grasped = self.object_grasped()
        lift = self.obj.pose.p[:, 2] - self._initial_height_m
        tick = min(self._tick if self._driven else self._release_tick, self.track.n_ticks)
        row = tick * self.track.substeps
        return dict(
            success=grasped & (lift >= LIFT_SUCCESS_M),
            is_grasped=grasped,
            lift_m=lift,
            driven=torch.tensor([self._driven], device=self.device),
            reflections=torch.tensor([int(self.track.reflections[row])], device=self.device),
            teleports=torch.tensor([int(self.track.jump[: row + 1].sum())], device=self.device),
        )

    def reset(self, *args, **kwargs):
        obs, info = super().reset(*args, **kwargs)
        info["instruction"] = self.instruction
        info["object_name"] = self.object_spec.name
        return obs, info

    # ----------------------------------------------------------- observations
    def _tcp_axis_angle(self) -> torch.Tensor:
        """TCP orientation as a world-frame rotation vector from ``TOOL_DOWN_ROTATION``, (1, 3) rad.

        ``Log(R_tcp R_ref^T)``: zero in the rest pose, and a world rotation ``r``
        commanded by the EE controller (``R <- Exp(r) R``) adds to it. The raw
        world-frame axis-angle of a tool-down pose would sit at its +-pi
        discontinuity and flip sign under noise (docs/movebench.md).
        """
        q = self.agent.tcp_pose.q.cpu().numpy().astype(np.float64)
        r_tcp = Rotation.from_quat(q[:, [1, 2, 3, 0]])  # SciPy wants x, y, z, w
        rel = r_tcp * Rotation.from_matrix(TOOL_DOWN_ROTATION).inv()
        return torch.as_tensor(rel.as_rotvec().astype(np.float32), device=self.device)

    def tcp_axis_angle(self) -> torch.Tensor:
        """Public name of the proprio rotation (see ``_tcp_axis_angle``), (1, 3) rad."""
        return self._tcp_axis_angle()

    def _gripper_width(self) -> torch.Tensor:
        width = getattr(self.agent, "gripper_width", None)
        if width is None:  # panda: two prismatic fingers, each 0..0.04 m
            width = self.agent.robot.get_qpos()[:, -2:].sum(dim=1)
        return width

    def _get_obs_agent(self):
        return dict(qpos=self.agent.robot.get_qpos(), qvel=self.agent.robot.get_qvel())

    def _get_obs_extra(self, info: dict):
        tcp = self.agent.tcp_pose
        proprio = torch.cat([tcp.p, self._tcp_axis_angle(), self._gripper_width()[:, None]], dim=1)
        obs = dict(proprio=proprio, tcp_pose=tcp.raw_pose)
        if self.obs_mode_struct.use_state:
            obs.update(
                obj_pose=self.obj.pose.raw_pose,
                obj_linear_velocity=self.obj.linear_velocity,
                is_grasped=info["is_grasped"],
            )
        return obs

    # ------------------------------------------------------------------ reward
    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """Reach + grasp + lift, in [0, 5]; 5 on success."""
        dist = torch.linalg.norm(self.obj.pose.p - self.agent.tcp_pose.p, dim=1)
        reward = 1 - torch.tanh(5 * dist)
        reward = reward + info["is_grasped"].float()
        lift = torch.clamp(info["lift_m"] / LIFT_SUCCESS_M, 0.0, 1.0)
        reward = reward + 2 * lift * info["is_grasped"].float()
        reward[info["success"]] = 5.0
        return reward

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs, action, info) / 5.0

    # ------------------------------------------------------------------- state
    def get_state_dict(self):
        """ManiSkill's sim state plus ``task`` (motion seed, object, tick, driven flag).

        Values are small integers stored as float32 (exact below 2**24).
        """
        state = super().get_state_dict()
        values = [self._motion_seed, self._object_index, self._tick, self._substep, int(self._driven)]
        state["task"] = torch.tensor([values], dtype=torch.float32, device=self.device)
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor = None):
        self._grasp_cache = None
        task = state.get("task")
        if task is not None:
            seed, index, tick, substep, driven = (int(round(float(x))) for x in task[0])
            if seed != self._motion_seed or index != self._object_index:
                self._configure_episode(seed, index)
                self._place_objects()
            self._tick, self._substep = tick, substep
            self._driven = bool(driven)
            self._release_tick = -1 if self._driven else tick
            self._obj_body.kinematic = self._driven
        super().set_state_dict(state, env_idx)
        if "controller" in state:
            # ManiSkill 3.0.1 saves the controller state but does not restore it; the
            # target-based EE controller would otherwise resume from a stale target.
            self.agent.set_controller_state(state["controller"])
        if task is not None and self._driven:
            # keep the pending kinematic target at the restored pose
            self._obj_body.kinematic_target = self.obj.pose.sp


for _suffix in ENV_SUFFIXES:
    register_env(f"MoveBench-{_suffix}-v1", max_episode_steps=MAX_EPISODE_STEPS, regime=_suffix)(
        MoveBenchPickEnv
    )
