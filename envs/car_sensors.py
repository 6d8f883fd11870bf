"""``LMKF/CarSensors-v0``: the MuJoCo car in a scenario world, observed through noisy sensors."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from lmkf_gym.envs.observers import EpisodeSetup
from lmkf_gym.envs.physics import CarPhysics
from lmkf_gym.envs.route import Route
from lmkf_gym.envs.render import CAR_RGBA, Overlay, draw_car, draw_legend, marker_scale, open_renderer
from lmkf_gym.envs.seeding import EpisodeSeeds
from lmkf_gym.envs.sensors import LandmarkSensor, Lidar, LidarTreeDetector
from lmkf_gym.envs.worlds import WorldSampler
from lmkf_gym.lmkf.noise import NoiseConfig
from lmkf_gym.envs.sensor_noise import noisy_control_normals, noisy_detections
from lmkf_gym.models.car import CarParams
from lmkf_gym.lmkf.validation import real_number
from lmkf_gym.models.scenarios import load_scenario



def _positive(name: str, value) -> float:
    value = real_number("CarSensorsEnv", name, value)
    if value <= 0:
        raise ValueError(f"CarSensorsEnv.{name} must be a finite number > 0, got {value!r}")
    return value

class SensorReadings:
    """Noise-free sensor values of one control step (what a sensor log records).

    Attributes: ``speed`` (reference point, m/s), ``steering`` (G, rad), ``heading`` (compass,
    rad), ``rear_speed`` (raw encoder speed, m/s), ``pose`` (true [x, y, theta]), ``epoch``
    (bool), ``det_range``, ``det_bearing``, ``det_id`` (visible landmarks, empty off-epoch),
    ``scan`` (lidar ranges or None), ``collision`` (bool).
    """

    __slots__ = ("speed", "steering", "heading", "rear_speed", "pose", "epoch", "det_range",
                 "det_bearing", "det_id", "scan", "collision")

    def __init__(self, **kw):
        for k in self.__slots__:
            setattr(self, k, kw.get(k))

    def __repr__(self):
        return f"SensorReadings(speed={self.speed:.3f}, steering={self.steering:.4f}, heading={self.heading:.4f}, " \
               f"epoch={self.epoch}, n_det={0 if self.det_id is None else len(self.det_id)})"


#: where landmark detections come from (``landmark_source``)
LANDMARK_SOURCES = ("oracle", "lidar")

_EMPTY_F = np.zeros(0)
_EMPTY_I = np.zeros(0, dtype=np.int64)


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only copy of ``a``."""
    a = a.copy()
    a.flags.writeable = False
    return a


class CarSensorsEnv(gym.Env):
    """A car-like robot driving among trees, observed through noisy odometry, compass and
    landmark (or lidar) sensors.

    ## Description

    The MuJoCo car of :mod:`models.car` (rear-wheel drive, Ackermann steering, wheelbase D) in
    the world of a scenario (:mod:`models.scenarios`: ground plane and one cylinder tree per
    landmark). Each control step (``noise.control_period_s``, 0.1 s by default) the action is
    applied and the physics advances ``control_period_s / timestep_s`` MuJoCo steps
    (10 at the defaults). The observation holds the readings of the step, with noise drawn from
    ``self.np_random`` by :func:`envs.sensor_noise.noisy_controls` (its float path) / :func:`envs.sensor_noise.noisy_detections`
    (the one noise implementation, shared with log replay). There is no task: the reward is 0
    and the episode never terminates (see ``LMKF/CarNav-v0`` for the navigation task).

    The **reference point** of the robot is the centre of the front axle (the point of eq. (1)
    of the paper, which moves along theta + G); ``info["true_pose"]`` is its pose and the
    landmark sensor sits there (``sensor_offset_m = (0, 0)``).

    ## Action Space

    ``Box([-max_speed_mps, -max_steer_rad], [max_speed_mps, max_steer_rad], float64)``:
    ``[speed, steering]``: the speed of the reference point in m/s (the rear drive is commanded
    ``speed * cos(G)``, so the front-axle centre moves at ``speed``) and the bicycle steering
    angle G in rad. Out-of-range actions are **clipped** to the space; then the change of G is
    limited to ``steer_rate_rad_s * dt`` per step (Bailey's RATEG). NaN or inf raises
    ``ValueError`` naming the field.

    ## Observation Space

    A flat ``Dict`` of ``Box`` es (fresh arrays every step; ``M = max_detections``):

    ============  =========  =====  ==============================================================
    key           shape      dtype  meaning
    ============  =========  =====  ==============================================================
    speed         (1,)       f64    odometry: mean speed of the reference point over the control
                                    interval that just ended, v_rear / cos G, v_rear from the
                                    rear encoder angle increments (m/s); 0 at reset
    steering      (1,)       f64    mean steering angle G over that interval, from the steering
                                    joints (rad); the current angle at reset
    heading       (1,)       f64    compass heading from the magnetometer now (rad, wrapped)
    det_range     (M,)       f64    ranges to the detected landmark centres (m), 0 padding
    det_bearing   (M,)       f64    bearings, 0 = forward, positive left (rad), 0 padding
    det_id        (M,)       i64    true landmark id of each detection, -1 clutter/padding;
                                    always -1 with ``landmark_source="lidar"`` (unknown ids)
    det_mask      (M,)       i8     1 for a valid detection
    epoch         (1,)       i8     1 on observation epochs (every ``steps_per_observation``
                                    steps, the first at reset); detections only then
    scan          (B,)       f64    lidar ranges (only with ``lidar=True``): the noise model of
                                    ``noise.lidar_*`` (LMS-class range noise, quantisation,
                                    dropouts); ``noise.lidar_max_range_m`` where no return;
                                    refreshed on epochs, ``lidar_max_range_m`` otherwise
    ============  =========  =====  ==============================================================

    Detections are sorted by true range (clutter last); beyond ``M`` the rest are dropped
    (``info["detections_dropped"]``).

    With ``landmark_source="lidar"`` the detections are not the oracle's: the noisy scan of
    the epoch goes through the tree extractor (:class:`envs.sensors.LidarTreeDetector`,
    :mod:`lmkf.perception.trees`): trunks are found by circle fits, some are missed (too few
    beams far away, occlusion, dropouts), clutter of the world may give false detections,
    ranges and bearings are those of the fitted centre, sorted by range, ids unknown. The
    ``scan`` is then always observed.

    ## Rewards

    Always 0 (this env is a sensor stream; tasks wrap it).

    ## Starting State

    At rest with the reference point at ``scenario.start_pose`` (or ``options["start_pose"]``).
    With ``scenario="random"`` the reset first draws the world's seed from ``np_random`` (or
    takes ``options["world_seed"]``) and moves the model's pool of tree geoms there.

    ## Episode End

    Never terminates. Truncated when MuJoCo becomes unstable (a warning reset the state, or a
    NaN): then ``info["sim_unstable"] = True``. Use ``max_episode_steps`` for a time limit.

    ## Info

    ``true_pose`` (x, y, theta of the reference point), ``true_ids`` (M,) (true ids of the
    reported detections, -1 for clutter; in lidar mode the true trunk within 0.5 m of each
    detection, for evaluation only; -1 padding past ``n_detections``, so the shape is fixed),
    ``n_detections``, ``world_seed`` (the seed of the world, -1 or the stored scenario's seed),
    ``collision`` (chassis touching a tree), ``sim_unstable``, ``epoch``, ``step``, ``time_s``,
    ``rear_wheel_speed`` (noise-free raw encoder speed), ``detections_dropped``. Every entry
    has a fixed shape, so vector envs can stack them. The noise-free readings of the step are
    ``env.unwrapped.clean_readings`` (a :class:`SensorReadings`).

    ## Arguments

    ================  ==============  ==============  =============================================
    name              type            default         meaning
    ================  ==============  ==============  =============================================
    scenario          str|Scenario    "closed_loop"   scenario name, .json path or object, or
                                                      "random": a new world every reset
                                                      (:mod:`envs.worlds`)
    noise             NoiseConfig     NoiseConfig()   sensor noise, ranges, timing (Table 1); on
                                                      random worlds the level's sigmas
    difficulty        int|None        0               random worlds: level 0, 1 or 2
                                                      (:func:`models.random_worlds.random_world`)
    world_split       str|None        "train"         random worlds: "train", "test" or "validation" seeds
    world_kwargs      dict|None       None            random worlds: overrides of the level
    wheelbase_m       float           1.0             D (m), > 0
    max_steer_rad     float           30 deg          |G| limit
    steer_rate_rad_s  float           20 deg/s        |dG/dt| limit
    max_speed_mps     float|None      5.0             speed limit of the action space (random
                                                      worlds: the level's)
    max_detections    int             64              size M of the detection arrays
    lidar             bool            False           add the ``scan`` observation
    landmark_source   str             "oracle"        "oracle" (ray at each centre, true ids) or
                                                      "lidar" (extracted from the scan, ids -1)
    lidar_beams       int             361             beams of the scan
    lidar_fov_rad     float           pi              field of view of the scan
    render_mode       str|None        None            "rgb_array" (top-down view)
    render_width      int             480             frame width (pixels)
    render_height     int             480             frame height (pixels)
    render_camera     str             "follow"        "follow" (centred on the car) or "map"
    render_distance_m float           60.0            visible height (m) for "follow"
    render_legend     bool            True            a small legend in the frame's corner
    timestep_s        float           0.01            MuJoCo timestep
    ================  ==============  ==============  =============================================

    ## Version History

    * v0: initial version (``landmark_source`` added later, default unchanged).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario="closed_loop", noise: NoiseConfig | None = None, *,
                 difficulty: int | None = None, world_split: str | None = None,
                 world_kwargs: dict | None = None,
                 wheelbase_m: float = 1.0, max_steer_rad: float = math.radians(30.0),
                 steer_rate_rad_s: float = math.radians(20.0), max_speed_mps: float | None = None,
                 max_detections: int = 64, lidar: bool = False, lidar_beams: int = 361,
                 lidar_fov_rad: float = math.pi, render_mode: str | None = None,
                 render_width: int = 480, render_height: int = 480, render_camera: str = "follow",
                 render_distance_m: float = 60.0, render_legend: bool = True, timestep_s: float = 0.01,
                 landmark_source: str = "oracle"):
        self.worlds = None
        if isinstance(scenario, str) and scenario == "random":
            self.worlds = WorldSampler(0 if difficulty is None else difficulty,
                                       "train" if world_split is None else world_split, world_kwargs)
            if noise is None:
                noise = self.worlds.noise()
            if max_speed_mps is None:
                max_speed_mps = self.worlds.speed_mps
        else:
            for name, value in (("difficulty", difficulty), ("world_split", world_split),
                                ("world_kwargs", world_kwargs)):
                if value is not None:
                    raise ValueError(f"{name} is only for scenario='random', got {name}={value!r} "
                                     f"with scenario={scenario!r}")
        max_speed_mps = 5.0 if max_speed_mps is None else max_speed_mps
        noise = NoiseConfig() if noise is None else noise
        if landmark_source not in LANDMARK_SOURCES:
            raise ValueError(f"landmark_source must be one of {list(LANDMARK_SOURCES)}, got {landmark_source!r}")
        self.landmark_source = landmark_source
        lidar = bool(lidar) or landmark_source == "lidar"
        if not isinstance(noise, NoiseConfig):
            raise ValueError(f"noise must be a NoiseConfig, got {type(noise).__name__}")
        # real numbers > 0 (numpy scalars ok; bools, strings refused), named in the error
        wheelbase_m, max_speed_mps, timestep_s = (
            _positive(name, value) for name, value in
            (("wheelbase_m", wheelbase_m), ("max_speed_mps", max_speed_mps), ("timestep_s", timestep_s)))
        if int(max_detections) < 1:
            raise ValueError(f"max_detections must be >= 1, got {max_detections!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be one of [None, 'rgb_array'], got {render_mode!r}")
        if render_camera not in ("follow", "map"):
            raise ValueError(f"render_camera must be one of ['follow', 'map'], got {render_camera!r}")
        substeps = noise.control_period_s / timestep_s
        if abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise ValueError(f"noise.control_period_s ({noise.control_period_s}) must be a whole multiple "
                             f"of timestep_s ({timestep_s})")
        if self.worlds is not None:
            self.world_seed = self.worlds.seed_range[0]
            self.scenario = self.worlds.world(self.world_seed)  # replaced at every reset
        else:
            self.scenario = load_scenario(scenario)
            self.world_seed = int(self.scenario.seed)
        self.noise = noise
        self.params = CarParams(wheelbase_m=float(wheelbase_m), max_steer_rad=float(max_steer_rad),
                                steer_rate_rad_s=float(steer_rate_rad_s))
        self.wheelbase_m = float(wheelbase_m)
        self.sensor_offset_m = (0.0, 0.0)
        self.dt = float(noise.control_period_s)
        self.steps_per_observation = noise.steps_per_observation
        self.max_speed_mps = float(max_speed_mps)
        self.max_detections = int(max_detections)
        self._substeps = int(round(substeps))
        self.render_mode = render_mode
        self.render_width, self.render_height = int(render_width), int(render_height)
        self.render_camera = render_camera
        self.render_distance_m = float(render_distance_m)
        pool = {} if self.worlds is None else dict(tree_slots=self.worlds.tree_slots,
                                                   extent_m=self.worlds.extent_m,
                                                   clutter_slots=self.worlds.clutter_slots)
        self.physics = CarPhysics(self.scenario, self.params, timestep_s=timestep_s,
                                  render_width=max(640, self.render_width),
                                  render_height=max(480, self.render_height), **pool)
        self.landmark_sensor = LandmarkSensor(self.physics, noise.max_range_m, noise.fov_rad)
        self.lidar = Lidar(self.physics, lidar_beams, lidar_fov_rad, noise.lidar_max_range_m) if lidar else None
        self.tree_detector = LidarTreeDetector(self.lidar, noise) if landmark_source == "lidar" else None

        M, L = self.max_detections, self.physics.tree_slots
        ms = self.params.max_steer_rad
        self.action_space = spaces.Box(np.array([-self.max_speed_mps, -ms]),
                                       np.array([self.max_speed_mps, ms]), dtype=np.float64)
        inf = np.inf
        obs = {
            "speed": spaces.Box(-inf, inf, (1,), np.float64),
            "steering": spaces.Box(-inf, inf, (1,), np.float64),
            "heading": spaces.Box(-np.pi, np.pi, (1,), np.float64),
            "det_range": spaces.Box(0.0, inf, (M,), np.float64),
            "det_bearing": spaces.Box(-np.pi, np.pi, (M,), np.float64),
            "det_id": spaces.Box(-1, max(L - 1, 0), (M,), np.int64),
            "det_mask": spaces.Box(0, 1, (M,), np.int8),
            "epoch": spaces.Box(0, 1, (1,), np.int8),
        }
        if self.lidar is not None:
            obs["scan"] = spaces.Box(0.0, noise.lidar_max_range_m, (self.lidar.n_beams,), np.float64)
        self.observation_space = spaces.Dict(obs)

        self._k = 0
        self._normals, self._i_normal = [], 0
        self._G_cmd = 0.0
        self._lo = self.action_space.low.tolist()
        self._hi = self.action_space.high.tolist()
        self._limits = (*self._lo, *self._hi)
        self._rate_step = self.params.steer_rate_rad_s * self.dt
        self._clean = None
        self._odometry_start = None
        self._zeros_f = np.zeros(M)
        self._minus_one = np.full(M, -1, dtype=np.int64)
        self._zeros_i8 = np.zeros(M, dtype=np.int8)
        self._epoch_flag = (np.zeros(1, dtype=np.int8), np.ones(1, dtype=np.int8))
        #: the raw observation goes only to an observer that reads it during the step and keeps
        #: none of its arrays (set by LMKF/CarNav-v0 for an observer without ``keeps_raw``): then a
        #: step without detections gets shared read-only arrays instead of fresh copies
        self.raw_private = False
        self._no_detections = tuple(_read_only(a) for a in (self._zeros_f, self._zeros_f, self._minus_one,
                                                            self._zeros_i8))
        self._epoch_flag_shared = tuple(_read_only(a) for a in self._epoch_flag)
        self.seeds = EpisodeSeeds()
        self._renderer = None
        self._camera = None
        self._scene_option = None
        self.overlay = Overlay()
        self.render_callbacks = []
        self.render_legend = bool(render_legend)
        self.legend = {}
        self.view_height_m = self.render_distance_m

    #: the keys ``reset(options=...)`` accepts
    RESET_OPTIONS = ("start_pose", "world_seed")

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        if options is not None:
            if not isinstance(options, dict):
                raise ValueError(f"reset(options=...) must be a dict with keys among "
                                 f"{list(self.RESET_OPTIONS)} or None, got {type(options).__name__}: {options!r}")
            unknown = [k for k in options if k not in self.RESET_OPTIONS]
            if unknown:
                raise ValueError(f"reset(options=...): unknown key(s) {', '.join(map(repr, unknown))}; "
                                 f"valid keys: {list(self.RESET_OPTIONS)}")
        super().reset(seed=seed)
        self.seeds.reset(self.np_random_seed, seed is not None)
        if self.worlds is not None:  # a new world, drawn first so that the seed fixes it
            if options and options.get("world_seed") is not None:
                self.world_seed = self.worlds.check_seed(options["world_seed"])
            else:
                self.world_seed = self.worlds.draw_seed(self.np_random)
            self.scenario = self.worlds.world(self.world_seed)
            self.physics.set_world(self.scenario)
            self.landmark_sensor.set_world()
        pose = None
        if options and options.get("start_pose") is not None:
            pose = np.asarray(options["start_pose"], dtype=float)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError(f"options['start_pose'] must be 3 finite numbers, got {options['start_pose']!r}")
        self.physics.reset(pose)
        if self.physics.collision():
            where = "options['start_pose']" if pose is not None else "the scenario's start pose"
            raise ValueError(f"{where} {np.asarray(self.physics.reference_pose()).round(3).tolist()} "
                             f"puts the car inside a tree (the chassis touches one); choose a free pose")
        self._odometry_start = None
        self._k = 0
        self._normals, self._i_normal = [], 0   # the episode's noise stream is new: no block drawn
        self._G_cmd = 0.0
        self.physics.set_controls(0.0, 0.0)
        return self._observe(False)

    def step(self, action):
        self.step_begin(action)
        return self.step_end(self.step_physics())

    # A step in three phases, so that a batched driver (envs.vector) can step the physics of
    # many envs at once between the two halves that stay per env.
    def step_begin(self, action) -> None:
        """Check the action, limit the steering rate, set the controls."""
        v, G = self._check_action(action)
        lim, g = self._rate_step, self._G_cmd
        lo, hi = g - lim, g + lim
        G = lo if lo > G else G          # min(max(G, lo), hi), the same value as the builtins give
        G = hi if hi < G else G
        self._G_cmd = G
        self.physics.set_controls(v * math.cos(G), G)

    def step_physics(self) -> bool:
        """The control period's MuJoCo steps (releases the GIL); False if MuJoCo was unstable."""
        return self.physics.step(self._substeps)

    def step_end(self, physics_ok: bool):
        """The step's readings after the physics: (obs, reward, terminated, truncated, info)."""
        self._k += 1
        obs, info = self._observe(not physics_ok)
        return obs, 0.0, False, info["sim_unstable"], info

    def _check_action(self, action):
        if type(action) is np.ndarray and action.shape == (2,) and action.dtype.char == "d":
            v, G = action.tolist()   # float64 already (what the spaces and the learners give)
        else:
            v, G = self._action_floats(action)
        if not math.isfinite(v):
            raise ValueError(f"action[0] (speed) must be finite, got {v!r}")
        if not math.isfinite(G):
            raise ValueError(f"action[1] (steering) must be finite, got {G!r}")
        # min(max(v, lo), hi) per component, as conditionals (the builtins' values: max keeps
        # its first argument unless the second is larger, min unless the second is smaller)
        v_lo, G_lo, v_hi, G_hi = self._limits
        v = v_lo if v_lo > v else v
        G = G_lo if G_lo > G else G
        return (v_hi if v_hi < v else v), (G_hi if G_hi < G else G)

    @staticmethod
    def _action_floats(action):
        """Any action as its 2 Python floats, else ValueError (dtype and shape named)."""
        a = np.asarray(action)
        if a.dtype.kind not in "iuf":   # complex, bool, str, object: refused, not cast with a warning
            raise ValueError(f"action must be 2 real numbers [speed, steering], got dtype {a.dtype}: {action!r}")
        a = a.astype(float, copy=False)
        if a.shape != (2,):
            a = a.reshape(-1)
            if a.shape != (2,):
                raise ValueError(f"action must have 2 elements [speed, steering], got shape {np.shape(action)}")
        return a.tolist()

    # -- sensing --------------------------------------------------------------------------
    def _observe(self, unstable: bool):
        _, G_now, heading, v_rear, pose, collision, s_rear = self.physics.readings()
        # odometry of the control interval that just ended (see envs.physics): mean speed from
        # the encoder angle increments, mean steering angle; nothing has moved yet at reset.
        if self._odometry_start is None:
            G, speed = G_now, 0.0
        else:
            s0, G0 = self._odometry_start
            G = 0.5 * (G0 + G_now)
            speed = (s_rear - s0) / (self.dt * math.cos(G))
        self._odometry_start = (s_rear, G_now)
        if not (math.isfinite(speed) and math.isfinite(heading) and math.isfinite(pose[0])
                and math.isfinite(G)):
            unstable = True
            speed, G, heading, v_rear, pose = 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0)
        rng = self.seeds.noise_rng
        noise = self.noise
        k = self._k
        spo = self.steps_per_observation
        epoch = k % spo == 0
        # the step's three control normals (envs.sensor_noise.noisy_controls' standard_normal(3)), from a
        # block drawn at once up to the next epoch's: the epoch's detection and lidar draws come
        # after its control noise, so no other draw falls inside a block and every value is the
        # one a call per step gives
        normals, i = self._normals, self._i_normal
        if i == len(normals):
            normals = self._normals = rng.standard_normal(3 * ((-k) % spo + 1)).tolist()
            i = 0
        self._i_normal = i + 3
        m_v, m_G, m_h = noisy_control_normals(speed, G, heading, noise, normals[i], normals[i + 1], normals[i + 2])
        dropped = 0
        scan = clean_scan = None
        r = b = ids = None
        if epoch and not unstable:
            det_range = self._zeros_f.copy()
            det_bearing = self._zeros_f.copy()
            det_id = self._minus_one.copy()
            det_mask = self._zeros_i8.copy()
            M = self.max_detections
            r, b, ids = self.landmark_sensor.detect(pose[2])
            if self.tree_detector is None:
                nr, nb, nid = noisy_detections(r, b, ids, noise, rng)
                tid = nid
            else:  # landmarks from the noisy scan: ids unknown, truth matched for info only
                clean_scan = self.lidar.scan(pose[2])
                scan = self.lidar.noisy(clean_scan, noise, rng)
                nr, nb, tid = self.tree_detector.detect(scan, pose, self.landmark_sensor.landmarks)
                nid = np.full(tid.shape[0], -1, dtype=np.int64)
            n = nr.shape[0]
            if n > M:
                dropped = n - M
                nr, nb, nid, tid = nr[:M], nb[:M], nid[:M], tid[:M]
                n = M
            det_range[:n] = nr
            det_bearing[:n] = nb
            det_id[:n] = nid
            det_mask[:n] = 1
            true_ids = self._minus_one.copy()  # fixed shape: -1 past n_detections
            true_ids[:n] = tid
            if self.lidar is not None and clean_scan is None:
                clean_scan = self.lidar.scan(pose[2])
                scan = self.lidar.noisy(clean_scan, noise, rng)
        else:
            if self.raw_private:   # no detections, and nobody keeps the raw arrays: the shared ones
                det_range, det_bearing, det_id, det_mask = self._no_detections
            else:
                det_range = self._zeros_f.copy()
                det_bearing = self._zeros_f.copy()
                det_id = self._minus_one.copy()
                det_mask = self._zeros_i8.copy()
            true_ids = self._minus_one.copy()
            n = 0
        if self.lidar is not None and scan is None:
            scan = np.full(self.lidar.n_beams, self.lidar.max_range_m)
        # noise-free readings, turned into a SensorReadings only when asked for
        self._clean = (speed, G, heading, v_rear, pose, epoch, r, b, ids, clean_scan, collision)
        obs = {
            "speed": np.array([m_v]),
            "steering": np.array([m_G]),
            "heading": np.array([m_h]),
            "det_range": det_range,
            "det_bearing": det_bearing,
            "det_id": det_id,
            "det_mask": det_mask,
            "epoch": self._epoch_flag_shared[epoch] if self.raw_private else self._epoch_flag[epoch].copy(),
        }
        if scan is not None:
            obs["scan"] = scan
        info = {
            "true_pose": np.array(pose),
            "true_ids": true_ids,
            "n_detections": n,
            "world_seed": self.world_seed,
            "collision": collision,
            "sim_unstable": unstable,
            "epoch": epoch,
            "step": self._k,
            "time_s": self._k * self.dt,
            "rear_wheel_speed": v_rear,
            "detections_dropped": dropped,
        }
        return obs, info

    def episode_setup(self, route=None) -> EpisodeSetup:
        """What an observer needs of this episode, as a value (:class:`EpisodeSetup`): the
        world, the noise, the car and the seeds; read after :meth:`reset`. ``route``: the
        route observed (default: the scenario's waypoints)."""
        return EpisodeSetup(
            landmarks=np.asarray(self.scenario.landmarks, dtype=float).reshape(-1, 2),
            start_pose=tuple(float(v) for v in self.physics.reference_pose()),
            noise=self.noise, wheelbase_m=self.wheelbase_m, dt=self.dt,
            landmark_source=self.landmark_source,
            route=Route(self.scenario.waypoints) if route is None else route,
            estimator_seq=self.seeds.estimator_seq)

    @property
    def clean_readings(self) -> SensorReadings | None:
        """The noise-free readings of the last step (what :func:`envs.record_log` records)."""
        c = self._clean
        if c is None:
            return None
        speed, G, heading, v_rear, pose, epoch, r, b, ids, scan, collision = c
        return SensorReadings(
            speed=speed, steering=G, heading=heading, rear_speed=v_rear, pose=np.array(pose),
            epoch=epoch, det_range=_EMPTY_F if r is None else r, det_bearing=_EMPTY_F if b is None else b,
            det_id=_EMPTY_I if ids is None else ids, scan=scan, collision=collision)

    # -- rendering ------------------------------------------------------------------------
    def set_overlay(self, *, poses=None, points=None, ellipses=None, paths=None) -> None:
        """Markers drawn on every frame until changed (see :class:`envs.render.Overlay`).

        ``poses``: list of ([x, y, theta], rgba); ``points``: list of ((n, 2) array, rgba,
        radius); ``ellipses``: list of (centre (2,), cov (2, 2), rgba); ``paths``: list of
        ((n, 2) array, rgba). Arguments left as None keep their current value.
        """
        for name, value in (("poses", poses), ("points", points), ("ellipses", ellipses), ("paths", paths)):
            if value is not None:
                setattr(self.overlay, name, list(value))

    def add_render_callback(self, fn) -> None:
        """Call ``fn(scene, env)`` after the scene is updated and before each frame is drawn;
        ``fn`` may append ``mjvGeom`` s (see :mod:`envs.render`)."""
        self.render_callbacks.append(fn)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = open_renderer(self.physics.model, self.render_height, self.render_width)
            self._camera = mujoco.MjvCamera()
            self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            self._camera.elevation = -90.0
            self._camera.azimuth = 90.0
            self._camera.orthographic = 1
            self._scene_option = mujoco.MjvOption()
            self._scene_option.geomgroup[:] = 0
            for g in (0, 1, 2, 3):
                self._scene_option.geomgroup[g] = 1
        cam = self._camera
        aspect = self.render_width / self.render_height
        if self.render_camera == "follow":
            p = self.physics.reference_position_3d()
            cam.lookat[:] = [p[0], p[1], 0.0]
            height = self.render_distance_m
        else:
            xmin, ymin, xmax, ymax = self.scenario.bounds(margin=10.0)
            cam.lookat[:] = [0.5 * (xmin + xmax), 0.5 * (ymin + ymax), 0.0]
            height = max(ymax - ymin, (xmax - xmin) / aspect)
        cam.distance = 50.0
        self.view_height_m = height
        # mujoco 4.1's orthographic free camera shows 2 d tan(fovy / 2) (fovy in degrees) at
        # distance d, like a perspective one at that distance (measured: frustum_top)
        self.physics.model.vis.global_.fovy = math.degrees(2.0 * math.atan(height / (2.0 * cam.distance)))
        self._renderer.update_scene(self.physics.data, cam, self._scene_option)
        scene = self._renderer.scene
        self.overlay.draw(scene)
        self.legend = {}
        for fn in self.render_callbacks:
            fn(scene, self)
        draw_car(scene, self.physics.reference_pose(), marker_scale(self))
        self.legend.setdefault("car (true)", CAR_RGBA)
        frame = self._renderer.render()
        return draw_legend(frame, self.legend) if self.render_legend else frame

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
