//! The world: a table, `n_blocks` 5 cm cubes and a Fetch-like parallel gripper in rapier3d.
//!
//! State and stepping are kept apart: everything that evolves lives in [`World::snapshot`]'s
//! bytes (the rapier sets, the gripper's targets, the step counter), while the pipeline that
//! steps it is a workspace rebuilt on restore. The world reads no clock, no environment and no
//! unseeded RNG: a reset is a pure function of the configuration and a reset seed, and a step a
//! pure function of the state and the action.
//!
//! The gripper: a kinematic, position-based hand whose origin is the grip point (the middle
//! between the finger pads) with a fixed orientation, fingers pointing down; two dynamic finger
//! pads on prismatic joints along y with position motors of bounded force. A cube is held by
//! contact and friction alone.

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::sim::rng::Rng;

/// Height of the table top (m).
pub const TABLE_TOP_Z_M: f32 = 0.40;
/// Centre and half-extents of the table box (m).
pub const TABLE_CENTRE_M: [f32; 3] = [1.3, 0.75, 0.2];
pub const TABLE_HALF_M: [f32; 3] = [0.25, 0.35, 0.2];
/// Half-extent of a block (m): blocks are 5 cm cubes.
pub const BLOCK_HALF_M: f32 = 0.025;
/// z of a block resting on the table (m).
pub const BLOCK_REST_Z_M: f32 = TABLE_TOP_Z_M + BLOCK_HALF_M;
/// The control period (s). Fixed: the observation's "x dt" terms and the action scale use it.
pub const CONTROL_DT_SECS: f32 = 0.04;
/// Largest finger opening, per finger (m): the distance from the grip point to a pad's inner face.
pub const FINGER_MAX_M: f32 = 0.05;
/// Values per block in the observation.
pub const BLOCK_OBS_LEN: usize = 15;
/// Values of the gripper ("body") part of the observation.
pub const BODY_OBS_LEN: usize = 10;
/// Action length: dx, dy, dz, fingers.
pub const ACTION_LEN: usize = 4;
/// Version of the newest snapshot layout. Layout 2 records the hand command; layout 1 (no
/// such field: the accumulated command implied) is still read, and still written for a world
/// with the accumulated command, so that such a world's snapshots and state hashes are the
/// bytes they were before the setting existed (old traces verify, old golden hashes hold).
/// A snapshot of any other version is refused.
pub const SNAPSHOT_VERSION: u32 = 2;
/// The first snapshot layout: the configuration without `hand_command`.
pub const SNAPSHOT_VERSION_ACCUMULATED: u32 = 1;

/// How an action's displacement becomes the hand's target (docs/world.md#the-hand-command).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HandCommand {
    /// Fetch's: every control step the target is the hand's current position plus the
    /// displacement, so the command never runs ahead of the hand and no hand state is hidden
    /// from the observation.
    RelativeToHand,
    /// The target keeps its own state: the previous target plus the displacement. Under the
    /// servo's lag the hand trails it by centimetres, a state the observation does not hold.
    /// The only command before the setting existed.
    Accumulated,
}

crate::named_enum!(HandCommand, "hand command", {
    RelativeToHand => "relative",
    Accumulated => "accumulated",
});

/// Everything that defines the world's physics. Serialised into every trace's run header, so a
/// replay builds the same world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Number of blocks, 1..=6 (one block: continuous goals only).
    pub n_blocks: usize,
    /// Engine steps per 0.04 s control step (each of `0.04 / substeps` seconds).
    pub substeps: u32,
    /// Rapier's internal solver substeps per engine step.
    pub solver_iterations: usize,
    /// Rapier's Coulomb friction model (one friction constraint per contact point) instead of
    /// its faster simplified one (one per manifold plus a twist constraint).
    pub coulomb_friction: bool,
    /// Rapier's length unit (m): the typical object size, which scales its tolerances.
    pub length_unit_m: f32,
    /// Block mass (kg).
    pub block_mass_kg: f32,
    /// Friction coefficient of blocks and table.
    pub block_friction: f32,
    /// Friction coefficient of the finger pads.
    pub pad_friction: f32,
    /// Mass of one finger (kg). 1 kg, not a real finger's 0.1-0.2: lighter pads, driven by
    /// their joints from the kinematic hand, flung the 2 kg blocks faster than the hand moved
    /// (with 0.2 kg a full-speed push launched a block at 1.8x the hand's speed, off the table;
    /// see `tests/it/regression.rs`). At 2 kg the fingers grew too slow for the scripted grasps.
    pub finger_mass_kg: f32,
    /// Finger motor stiffness (N/m) and damping (N s/m) of the position motor.
    pub finger_stiffness: f32,
    pub finger_damping: f32,
    /// Largest force of one finger motor (N): the grasp force.
    pub finger_max_force_n: f32,
    /// Metres of hand motion per unit of action, per control step.
    pub action_scale_m: f32,
    /// Speed limit of the hand (m/s).
    pub hand_max_speed_mps: f32,
    /// Acceleration limit of the hand (m/s^2), so a grasped block is never jerked harder than
    /// the fingers can hold.
    pub hand_max_accel_mps2: f32,
    /// Time constant of the hand's servo towards its target (s).
    pub hand_response_secs: f32,
    /// Grip point at reset (m).
    pub gripper_start_m: [f32; 3],
    /// Box the hand target is clamped to (m): keeps the fingers out of the table.
    pub workspace_min_m: [f32; 3],
    pub workspace_max_m: [f32; 3],
    /// How an action moves the hand's target: "relative" (to the hand, as Fetch) or
    /// "accumulated" (to the previous target). Recorded traces that predate the setting are
    /// read as "accumulated" ([`WorldConfig::from_recorded_json`]).
    pub hand_command: HandCommand,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            n_blocks: 5,
            substeps: 4,
            solver_iterations: 4,
            coulomb_friction: false,
            length_unit_m: 0.05,
            block_mass_kg: 2.0,
            block_friction: 1.0,
            pad_friction: 1.2,
            finger_mass_kg: 1.0,
            finger_stiffness: 5000.0,
            finger_damping: 60.0,
            finger_max_force_n: 300.0,
            action_scale_m: 0.05,
            hand_max_speed_mps: 1.5,
            hand_max_accel_mps2: 20.0,
            hand_response_secs: 0.03,
            gripper_start_m: [1.34, 0.75, 0.53],
            workspace_min_m: [1.05, 0.40, 0.422],
            workspace_max_m: [1.55, 1.10, 0.75],
            hand_command: HandCommand::RelativeToHand,
        }
    }
}

/// Settings added after the first recorded traces, with the value that reproduces a trace
/// recorded before each existed. A recorded configuration that lacks one gets this value.
const WORLD_SETTINGS_ADDED: &[(&str, &str)] = &[("hand_command", "accumulated")];

/// Layout 1's configuration: [`WorldConfig`] as it was before `hand_command`. Frozen: it is the
/// byte layout of old snapshots, never to be changed.
#[derive(Serialize, Deserialize)]
struct WorldConfigLayout1 {
    n_blocks: usize,
    substeps: u32,
    solver_iterations: usize,
    coulomb_friction: bool,
    length_unit_m: f32,
    block_mass_kg: f32,
    block_friction: f32,
    pad_friction: f32,
    finger_mass_kg: f32,
    finger_stiffness: f32,
    finger_damping: f32,
    finger_max_force_n: f32,
    action_scale_m: f32,
    hand_max_speed_mps: f32,
    hand_max_accel_mps2: f32,
    hand_response_secs: f32,
    gripper_start_m: [f32; 3],
    workspace_min_m: [f32; 3],
    workspace_max_m: [f32; 3],
}

impl WorldConfigLayout1 {
    fn of(c: &WorldConfig) -> WorldConfigLayout1 {
        WorldConfigLayout1 {
            n_blocks: c.n_blocks,
            substeps: c.substeps,
            solver_iterations: c.solver_iterations,
            coulomb_friction: c.coulomb_friction,
            length_unit_m: c.length_unit_m,
            block_mass_kg: c.block_mass_kg,
            block_friction: c.block_friction,
            pad_friction: c.pad_friction,
            finger_mass_kg: c.finger_mass_kg,
            finger_stiffness: c.finger_stiffness,
            finger_damping: c.finger_damping,
            finger_max_force_n: c.finger_max_force_n,
            action_scale_m: c.action_scale_m,
            hand_max_speed_mps: c.hand_max_speed_mps,
            hand_max_accel_mps2: c.hand_max_accel_mps2,
            hand_response_secs: c.hand_response_secs,
            gripper_start_m: c.gripper_start_m,
            workspace_min_m: c.workspace_min_m,
            workspace_max_m: c.workspace_max_m,
        }
    }

    fn into_config(self) -> WorldConfig {
        WorldConfig {
            n_blocks: self.n_blocks,
            substeps: self.substeps,
            solver_iterations: self.solver_iterations,
            coulomb_friction: self.coulomb_friction,
            length_unit_m: self.length_unit_m,
            block_mass_kg: self.block_mass_kg,
            block_friction: self.block_friction,
            pad_friction: self.pad_friction,
            finger_mass_kg: self.finger_mass_kg,
            finger_stiffness: self.finger_stiffness,
            finger_damping: self.finger_damping,
            finger_max_force_n: self.finger_max_force_n,
            action_scale_m: self.action_scale_m,
            hand_max_speed_mps: self.hand_max_speed_mps,
            hand_max_accel_mps2: self.hand_max_accel_mps2,
            hand_response_secs: self.hand_response_secs,
            gripper_start_m: self.gripper_start_m,
            workspace_min_m: self.workspace_min_m,
            workspace_max_m: self.workspace_max_m,
            hand_command: HandCommand::Accumulated,
        }
    }
}

/// Half-extents of a finger pad (m): x across the pad, y its thickness, z its height. Shorter
/// than a cube so its tips stay above the grasped cube's bottom face.
pub const PAD_HALF_M: [f32; 3] = [0.02, 0.006, 0.016];
const GROUP_FINGER: Group = Group::GROUP_2;

/// Why a world could not be built or restored.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("number of blocks {n_blocks} is outside 1..=6")]
    BlockCount { n_blocks: usize },
    #[error("substeps must be in 1..=64, found {substeps}")]
    Substeps { substeps: u32 },
    #[error("solver iterations must be in 1..=64, found {iterations}")]
    SolverIterations { iterations: usize },
    #[error("world configuration field {field} = {value} is out of range")]
    OutOfRange { field: &'static str, value: f32 },
    #[error(
        "world configuration's workspace is empty on axis {axis}: workspace_min_m {min} > \
         workspace_max_m {max}"
    )]
    EmptyWorkspace { axis: usize, min: f32, max: f32 },
    #[error("world snapshot does not decode: {reason}")]
    BadSnapshot { reason: String },
    #[error("world snapshot has layout version {found}, this build reads 1..={supported}")]
    SnapshotVersion { found: u32, supported: u32 },
    #[error(
        "stacked reset of height {height} needs at least that many blocks, world has {n_blocks}"
    )]
    StackHeight { height: usize, n_blocks: usize },
}

impl WorldConfig {
    /// A configuration as a trace recorded it (JSON): a setting the recording build did not
    /// have takes the value that build behaved as (`hand_command`: "accumulated"), never
    /// today's default.
    pub fn from_recorded_json(text: &str) -> Result<WorldConfig, serde_json::Error> {
        let mut value: serde_json::Value = serde_json::from_str(text)?;
        if let Some(fields) = value.as_object_mut() {
            for (key, recorded_default) in WORLD_SETTINGS_ADDED {
                if !fields.contains_key(*key) {
                    fields.insert((*key).into(), (*recorded_default).into());
                }
            }
        }
        serde_json::from_value(value)
    }

    pub fn validate(&self) -> Result<(), WorldError> {
        if !(1..=6).contains(&self.n_blocks) {
            return Err(WorldError::BlockCount {
                n_blocks: self.n_blocks,
            });
        }
        // Bounded, so that a hand-made trace cannot make a replay spin for hours.
        if !(1..=64).contains(&self.substeps) {
            return Err(WorldError::Substeps {
                substeps: self.substeps,
            });
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(WorldError::SolverIterations {
                iterations: self.solver_iterations,
            });
        }
        let positive = [
            ("length_unit_m", self.length_unit_m),
            ("block_mass_kg", self.block_mass_kg),
            ("finger_mass_kg", self.finger_mass_kg),
            ("finger_max_force_n", self.finger_max_force_n),
            ("hand_max_speed_mps", self.hand_max_speed_mps),
            ("hand_max_accel_mps2", self.hand_max_accel_mps2),
            ("hand_response_secs", self.hand_response_secs),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0 && value < 1e6) {
                return Err(WorldError::OutOfRange { field, value });
            }
        }
        let non_negative = [
            ("block_friction", self.block_friction),
            ("pad_friction", self.pad_friction),
            ("finger_stiffness", self.finger_stiffness),
            ("finger_damping", self.finger_damping),
            ("action_scale_m", self.action_scale_m),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && (0.0..1e6).contains(&value)) {
                return Err(WorldError::OutOfRange { field, value });
            }
        }
        let points = [
            ("gripper_start_m", self.gripper_start_m),
            ("workspace_min_m", self.workspace_min_m),
            ("workspace_max_m", self.workspace_max_m),
        ];
        for (field, point) in points {
            if let Some(&value) = point.iter().find(|v| !v.is_finite() || v.abs() > 100.0) {
                return Err(WorldError::OutOfRange { field, value });
            }
        }
        // The hand's target is clamped into the workspace box, which must not be empty.
        for axis in 0..3 {
            let (min, max) = (self.workspace_min_m[axis], self.workspace_max_m[axis]);
            if min > max {
                return Err(WorldError::EmptyWorkspace { axis, min, max });
            }
        }
        Ok(())
    }

    /// Length of the observation vector: 10 + 15 n.
    pub fn obs_len(&self) -> usize {
        BODY_OBS_LEN + BLOCK_OBS_LEN * self.n_blocks
    }
}

/// A `Vec<u8>` writer whose every write is inlined. The encoder writes a world as thousands
/// of 1- to 8-byte values; through `Vec`'s own `Write` they showed in a replay profile as
/// calls to `memmove` with a run-time length. Inlined, the length is a constant at each call.
/// The bytes are the same (`state_hashes_are_of_the_snapshot` compares this path with
/// [`World::snapshot`]'s plain `Vec`).
struct InlineWriter<'a>(&'a mut Vec<u8>);

impl std::io::Write for InlineWriter<'_> {
    #[inline(always)]
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.write_all(buf)?;
        Ok(buf.len())
    }

    #[inline(always)]
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        let v = &mut *self.0;
        v.reserve(buf.len());
        let len = v.len();
        // SAFETY: `reserve` made room for `buf.len()` more bytes past `len`, which the copy
        // initialises before `set_len` counts them; `buf` cannot alias `v`'s spare capacity.
        unsafe {
            std::ptr::copy_nonoverlapping(buf.as_ptr(), v.as_mut_ptr().add(len), buf.len());
            v.set_len(len + buf.len());
        }
        Ok(())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// The evolving state. Serialised whole by [`World::snapshot`]; field order is the byte layout.
#[derive(Serialize, Deserialize)]
struct WorldState {
    physics: PhysicsWorld,
    hand: RigidBodyHandle,
    fingers: [RigidBodyHandle; 2],
    finger_joints: [ImpulseJointHandle; 2],
    blocks: Vec<RigidBodyHandle>,
    /// Where the hand is heading this control step, after clamping (m).
    hand_target: [f32; 3],
    /// Velocity of the hand (m/s), integrated by the world (the hand is kinematic).
    hand_velocity: [f32; 3],
    /// Opening each finger motor is driven to (m).
    finger_target: f32,
    /// Control steps since the reset.
    steps: u64,
}

#[derive(Serialize)]
struct SnapshotRef<'a> {
    version: u32,
    config: &'a WorldConfig,
    state: &'a WorldState,
}

#[derive(Deserialize)]
struct SnapshotOwned {
    #[allow(dead_code)] // the layout tag, read by the version peek before decoding
    version: u32,
    config: WorldConfig,
    state: WorldState,
}

/// Layout 1 (see [`SNAPSHOT_VERSION`]).
#[derive(Serialize)]
struct SnapshotRefLayout1<'a> {
    version: u32,
    config: WorldConfigLayout1,
    state: &'a WorldState,
}

#[derive(Deserialize)]
struct SnapshotOwnedLayout1 {
    #[allow(dead_code)] // the layout tag, read by the version peek before decoding
    version: u32,
    config: WorldConfigLayout1,
    state: WorldState,
}

/// How the blocks were placed by a reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ResetKind {
    /// Every block on the table, never stacked, at least sqrt(2) * 5 cm apart (xy).
    Semantic,
    /// An exact stack of the given height at a random base, the other blocks as above.
    Stacked { height: usize },
    /// As `Semantic`, and block 0 (placed first) at least 0.09 m (xy) from the gripper start:
    /// the original's training reset with more than 4 blocks, whose table reset is a no-stack
    /// goal draw with the base kept clear of the gripper
    /// (`goals::BASE_CLEAR_OF_START_XY_M`). Appended last: the other variants keep their
    /// encodings.
    SemanticClearOfStart,
}

impl ResetKind {
    pub fn label(&self) -> String {
        match self {
            ResetKind::Semantic => "semantic".to_string(),
            ResetKind::Stacked { height } => format!("stacked:{height}"),
            ResetKind::SemanticClearOfStart => "semantic:clear-of-start".to_string(),
        }
    }

    pub fn parse(s: &str) -> Option<ResetKind> {
        if s == "semantic" {
            return Some(ResetKind::Semantic);
        }
        if s == "semantic:clear-of-start" {
            return Some(ResetKind::SemanticClearOfStart);
        }
        let h = s.strip_prefix("stacked:")?.parse().ok()?;
        Some(ResetKind::Stacked { height: h })
    }
}

/// The simulated scene. See the module docs.
pub struct World {
    config: WorldConfig,
    state: WorldState,
}

/// Minimum xy distance between block centres at a semantic reset (m): sqrt(2) * 0.05.
pub const RESET_MIN_DIST_M: f32 = 0.070_710_68;
/// Half-width of the square around the gripper start where resets put blocks (m).
pub const RESET_SPREAD_M: f32 = 0.15;

/// Block positions of a reset, drawn from `rng`: a pure function of the inputs.
pub fn reset_positions(
    config: &WorldConfig,
    kind: ResetKind,
    rng: &mut Rng,
) -> Result<Vec<[f32; 3]>, WorldError> {
    let n = config.n_blocks;
    let [sx, sy, _] = config.gripper_start_m;
    let mut positions: Vec<[f32; 3]> = Vec::with_capacity(n);
    let mut order: Vec<usize> = (0..n).collect();
    let mut placed = vec![[0.0f32; 3]; n];
    let mut stack_height = 0;
    if let ResetKind::Stacked { height } = kind {
        if height > n || height < 2 {
            return Err(WorldError::StackHeight {
                height,
                n_blocks: n,
            });
        }
        stack_height = height;
        rng.shuffle(&mut order);
        let bx = sx + rng.range_f32(-RESET_SPREAD_M, RESET_SPREAD_M);
        let by = sy + rng.range_f32(-RESET_SPREAD_M, RESET_SPREAD_M);
        for (level, &b) in order.iter().take(height).enumerate() {
            placed[b] = [bx, by, BLOCK_REST_Z_M + 2.0 * BLOCK_HALF_M * level as f32];
            positions.push([bx, by, 0.0]);
        }
    }
    for &b in order.iter().skip(stack_height) {
        // Rejection sampling; the square holds far more than 6 blocks at this spacing, but
        // bound the loop and fall back to a deterministic grid point so it can never hang.
        let clear_of_start = kind == ResetKind::SemanticClearOfStart && b == 0;
        let mut chosen = None;
        for _ in 0..10_000 {
            let x = sx + rng.range_f32(-RESET_SPREAD_M, RESET_SPREAD_M);
            let y = sy + rng.range_f32(-RESET_SPREAD_M, RESET_SPREAD_M);
            let spaced = positions.iter().all(|p| {
                let (dx, dy) = (p[0] - x, p[1] - y);
                (dx * dx + dy * dy).sqrt() >= RESET_MIN_DIST_M
            });
            let (dx, dy) = (x - sx, y - sy);
            let clear = !clear_of_start
                || (dx * dx + dy * dy).sqrt() >= crate::sim::goals::BASE_CLEAR_OF_START_XY_M;
            let ok = spaced && clear;
            if ok {
                chosen = Some([x, y]);
                break;
            }
        }
        let [x, y] = chosen.unwrap_or([
            sx - 0.12 + 0.08 * (b % 4) as f32,
            sy - 0.12 + 0.08 * (b / 4) as f32,
        ]);
        positions.push([x, y, 0.0]);
        placed[b] = [x, y, BLOCK_REST_Z_M];
    }
    Ok(placed)
}

impl World {
    /// A world in the reset state drawn from `reset_seed`.
    pub fn new(
        config: &WorldConfig,
        kind: ResetKind,
        reset_seed: u64,
    ) -> Result<World, WorldError> {
        config.validate()?;
        let mut rng = Rng::new(reset_seed);
        let positions = reset_positions(config, kind, &mut rng)?;
        Ok(World::with_blocks(config, &positions))
    }

    /// A world with the gripper at its start, fingers open, and the blocks resting at
    /// `positions` (axis-aligned). `positions.len()` must equal `config.n_blocks`.
    pub fn with_blocks(config: &WorldConfig, positions: &[[f32; 3]]) -> World {
        assert_eq!(positions.len(), config.n_blocks, "one position per block");
        let mut physics = PhysicsWorld::default();
        physics.gravity = GRAVITY;
        physics.integration_parameters = engine_parameters(config);

        // Table and a floor far below it (a fallen block comes to rest instead of falling forever).
        let [tx, ty, tz] = TABLE_CENTRE_M;
        let [hx, hy, hz] = TABLE_HALF_M;
        physics.insert_collider(
            ColliderBuilder::cuboid(hx, hy, hz)
                .translation(Vector::new(tx, ty, tz))
                .friction(config.block_friction)
                .restitution(0.0),
            None,
        );
        physics.insert_collider(
            ColliderBuilder::cuboid(3.0, 3.0, 0.05)
                .translation(Vector::new(tx, ty, -0.05))
                .friction(1.0),
            None,
        );

        let mut blocks = Vec::with_capacity(positions.len());
        for p in positions {
            let (body, _) = physics.insert(
                RigidBodyBuilder::dynamic().translation(Vector::new(p[0], p[1], p[2])),
                ColliderBuilder::cuboid(BLOCK_HALF_M, BLOCK_HALF_M, BLOCK_HALF_M)
                    .mass(config.block_mass_kg)
                    .friction(config.block_friction)
                    .restitution(0.0),
            );
            blocks.push(body);
        }

        let [gx, gy, gz] = config.gripper_start_m;
        let hand = physics.insert_body(
            RigidBodyBuilder::kinematic_position_based().translation(Vector::new(gx, gy, gz)),
        );
        let mut fingers = [hand; 2];
        let mut finger_joints = [ImpulseJointHandle::invalid(); 2];
        for (k, side) in [1.0f32, -1.0].into_iter().enumerate() {
            let y = gy + side * (FINGER_MAX_M + PAD_HALF_M[1]);
            let (finger, _) = physics.insert(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(gx, y, gz))
                    .lock_rotations()
                    .can_sleep(false)
                    .gravity_scale(0.0),
                ColliderBuilder::cuboid(PAD_HALF_M[0], PAD_HALF_M[1], PAD_HALF_M[2])
                    .mass(config.finger_mass_kg)
                    .friction(config.pad_friction)
                    .restitution(0.0)
                    .collision_groups(InteractionGroups::new(
                        GROUP_FINGER,
                        Group::ALL ^ GROUP_FINGER,
                        InteractionTestMode::And,
                    )),
            );
            // Joint coordinate = the opening: distance from the grip point to the pad's inner face.
            let joint = PrismaticJointBuilder::new(Vector::new(0.0, side, 0.0))
                .local_anchor1(Vector::ZERO)
                .local_anchor2(Vector::new(0.0, -side * PAD_HALF_M[1], 0.0))
                .limits([0.0, FINGER_MAX_M])
                .motor_model(MotorModel::ForceBased)
                .motor_position(FINGER_MAX_M, config.finger_stiffness, config.finger_damping)
                .motor_max_force(config.finger_max_force_n);
            finger_joints[k] = physics.insert_impulse_joint(hand, finger, joint);
            fingers[k] = finger;
        }

        World {
            config: config.clone(),
            state: WorldState {
                physics,
                hand,
                fingers,
                finger_joints,
                blocks,
                hand_target: config.gripper_start_m,
                hand_velocity: [0.0; 3],
                finger_target: FINGER_MAX_M,
                steps: 0,
            },
        }
    }

    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    pub fn n_blocks(&self) -> usize {
        self.config.n_blocks
    }

    /// Control steps since the reset.
    pub fn steps(&self) -> u64 {
        self.state.steps
    }

    /// One 0.04 s control step. `action` is clipped to [-1, 1]: a[0..3] * `action_scale_m` is
    /// added to the hand's position (the relative command, Fetch's) or to the previous hand
    /// target (the accumulated one), then clamped to the workspace, giving the new target;
    /// a[3] is added to the current finger opening to give the fingers' position target
    /// (clipped to [0, 0.05]). A non-finite entry counts as 0.
    pub fn step(&mut self, action: [f32; 4]) {
        let a = action.map(|v| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        });
        let cfg = &self.config;
        let st = &mut self.state;
        let start = st.physics.bodies[st.hand].translation();
        // The point the displacement is added to, and where this step's reference line starts.
        let origin = match cfg.hand_command {
            HandCommand::RelativeToHand => v3(start),
            HandCommand::Accumulated => st.hand_target,
        };
        let mut target = [0.0f32; 3];
        for i in 0..3 {
            target[i] = (origin[i] + a[i] * cfg.action_scale_m)
                .clamp(cfg.workspace_min_m[i], cfg.workspace_max_m[i]);
        }
        let previous_target = Vector::new(origin[0], origin[1], origin[2]);
        st.hand_target = target;
        let opening = finger_openings(st);
        let current = 0.5 * (opening[0] + opening[1]);
        st.finger_target = (current + a[3]).clamp(0.0, FINGER_MAX_M);
        for k in 0..2 {
            if let Some(joint) = st.physics.impulse_joints.get_mut(st.finger_joints[k], true) {
                joint.data.set_motor_position(
                    JointAxis::LinX,
                    st.finger_target,
                    cfg.finger_stiffness,
                    cfg.finger_damping,
                );
            }
        }
        let target_v = Vector::new(target[0], target[1], target[2]);
        let dt = CONTROL_DT_SECS / cfg.substeps as f32;
        let mut pos = start;
        let mut vel = Vector::new(
            st.hand_velocity[0],
            st.hand_velocity[1],
            st.hand_velocity[2],
        );
        // The reference moves along a straight line from the origin (the hand, or the previous
        // target) to the new target over the control step; the hand servoes onto it (a first-order lag of
        // `hand_response_secs`: no overshoot), within the speed and acceleration limits. A
        // steady stream of actions gives a steady hand, never a burst-and-brake within each
        // control step (which would throw a block off a carried stack).
        for k in 1..=cfg.substeps {
            let reference =
                previous_target + (target_v - previous_target) * (k as f32 / cfg.substeps as f32);
            let mut desired = (reference - pos) * (1.0 / cfg.hand_response_secs);
            let speed = desired.length();
            if speed > cfg.hand_max_speed_mps {
                desired *= cfg.hand_max_speed_mps / speed;
            }
            let dv = desired - vel;
            let max_dv = cfg.hand_max_accel_mps2 * dt;
            let dv_len = dv.length();
            vel += if dv_len > max_dv {
                dv * (max_dv / dv_len)
            } else {
                dv
            };
            pos += vel * dt;
            st.physics.bodies[st.hand].set_next_kinematic_translation(pos);
            st.physics.step();
        }
        st.hand_velocity = v3(vel);
        st.steps += 1;
    }

    /// The grip point (m).
    pub fn grip_position(&self) -> [f32; 3] {
        v3(self.state.physics.bodies[self.state.hand].translation())
    }

    /// The hand target after the last action's clamping (m).
    pub fn hand_target(&self) -> [f32; 3] {
        self.state.hand_target
    }

    /// The point the next action's displacement is added to: the grip point under the
    /// relative command, the last hand target under the accumulated one. A controller that
    /// steers this point steers the hand under either command.
    pub fn command_origin(&self) -> [f32; 3] {
        match self.config.hand_command {
            HandCommand::RelativeToHand => self.grip_position(),
            HandCommand::Accumulated => self.state.hand_target,
        }
    }

    /// Opening of each finger (m), 0 closed, 0.05 fully open.
    pub fn finger_openings(&self) -> [f32; 2] {
        finger_openings(&self.state)
    }

    /// Block centres (m), block i at index i.
    pub fn block_positions(&self) -> Vec<[f32; 3]> {
        self.state
            .blocks
            .iter()
            .map(|&b| v3(self.state.physics.bodies[b].translation()))
            .collect()
    }

    /// Block orientations as unit quaternions [x, y, z, w].
    pub fn block_rotations(&self) -> Vec<[f32; 4]> {
        self.state
            .blocks
            .iter()
            .map(|&b| {
                let q = self.state.physics.bodies[b].rotation();
                [q.x, q.y, q.z, q.w]
            })
            .collect()
    }

    /// The observation, 10 + 15 n values (layout: docs/world.md#observation).
    pub fn observation(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.config.obs_len()];
        self.observation_into(&mut out);
        out
    }

    /// [`World::observation`] into a caller's buffer of length `obs_len()`.
    pub fn observation_into(&self, out: &mut [f32]) {
        let st = &self.state;
        let bodies = &st.physics.bodies;
        let dt = CONTROL_DT_SECS;
        let hand = &bodies[st.hand];
        let grip = hand.translation();
        let grip_v = Vector::new(
            st.hand_velocity[0],
            st.hand_velocity[1],
            st.hand_velocity[2],
        );
        let open = finger_openings(st);
        let open_v = finger_velocities(st);
        out[0..3].copy_from_slice(&v3(grip));
        out[3] = open[0];
        out[4] = open[1];
        out[5..8].copy_from_slice(&v3(grip_v * dt));
        out[8] = open_v[0] * dt;
        out[9] = open_v[1] * dt;
        for (i, &b) in st.blocks.iter().enumerate() {
            let body = &bodies[b];
            let o =
                &mut out[BODY_OBS_LEN + BLOCK_OBS_LEN * i..BODY_OBS_LEN + BLOCK_OBS_LEN * (i + 1)];
            let p = body.translation();
            let q = body.rotation();
            o[0..3].copy_from_slice(&v3(p));
            o[3..6].copy_from_slice(&quat_to_euler([q.x, q.y, q.z, q.w]));
            o[6..9].copy_from_slice(&v3(body.angvel() * dt));
            o[9..12].copy_from_slice(&v3((body.linvel() - grip_v) * dt));
            o[12..15].copy_from_slice(&v3(p - grip));
        }
    }

    /// The whole evolving state as bytes: restoring them with [`World::restore`] gives a world
    /// that steps on byte-identically.
    pub fn snapshot(&self) -> Vec<u8> {
        let mut bytes = Vec::new();
        self.encode_snapshot(&mut bytes);
        bytes
    }

    /// A 32-byte blake3 hash of [`World::snapshot`]: the world hash of traces written before
    /// [`World::state_xxh3`] (format v1 step field `world_hash`).
    pub fn state_hash(&self) -> [u8; 32] {
        self.with_snapshot_bytes(snapshot_blake3)
    }

    /// The 128-bit XXH3 hash of [`World::snapshot`], big-endian (xxHash's canonical form, as
    /// `xxhsum -H2` prints it): the world hash traces now carry (step field `world_xxh3`).
    /// The same bytes as [`World::state_hash`] hashes, so the same state is compared; XXH3 is
    /// not cryptographic, which a check of a simulation against its own recording does not
    /// need, and is several times faster on these 14 KB (`reports/bench/README.md`).
    pub fn state_xxh3(&self) -> [u8; 16] {
        self.with_snapshot_bytes(snapshot_xxh3)
    }

    /// Calls `f` with [`World::snapshot`]'s bytes, encoded into a buffer kept per thread and
    /// then hashed in one call: one-shot hashing runs over long runs of bytes (blake3 hashes
    /// its 1 KiB chunks in parallel SIMD lanes), where feeding a hasher the encoder's many
    /// small writes one at a time cost more than the step itself.
    fn with_snapshot_bytes<T>(&self, f: impl FnOnce(&[u8]) -> T) -> T {
        thread_local! {
            static SNAPSHOT_SCRATCH: std::cell::RefCell<Vec<u8>> = const {
                std::cell::RefCell::new(Vec::new())
            };
        }
        SNAPSHOT_SCRATCH.with(|scratch| {
            let mut bytes = scratch.borrow_mut();
            bytes.clear();
            self.encode_snapshot(&mut InlineWriter(&mut bytes));
            f(&bytes)
        })
    }

    /// The physics state, for the tests that tamper with one field of it.
    #[cfg(test)]
    pub(crate) fn physics_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.state.physics
    }

    /// Block `i`'s body, for the tests that tamper with it.
    #[cfg(test)]
    pub(crate) fn block_body(&self, i: usize) -> RigidBodyHandle {
        self.state.blocks[i]
    }

    /// Finger `k`'s joint, for the tests that tamper with its motor.
    #[cfg(test)]
    pub(crate) fn finger_joint(&self, k: usize) -> ImpulseJointHandle {
        self.state.finger_joints[k]
    }

    /// The snapshot layout this world is written in: 1 for the accumulated hand command (its
    /// bytes as before the setting existed), else the newest.
    pub fn snapshot_version(&self) -> u32 {
        match self.config.hand_command {
            HandCommand::Accumulated => SNAPSHOT_VERSION_ACCUMULATED,
            HandCommand::RelativeToHand => SNAPSHOT_VERSION,
        }
    }

    fn encode_snapshot(&self, out: &mut impl std::io::Write) {
        let written = match self.snapshot_version() {
            SNAPSHOT_VERSION_ACCUMULATED => bincode::serialize_into(
                out,
                &SnapshotRefLayout1 {
                    version: SNAPSHOT_VERSION_ACCUMULATED,
                    config: WorldConfigLayout1::of(&self.config),
                    state: &self.state,
                },
            ),
            version => bincode::serialize_into(
                out,
                &SnapshotRef {
                    version,
                    config: &self.config,
                    state: &self.state,
                },
            ),
        };
        written.expect("serialising the world to memory cannot fail");
    }

    /// The world a snapshot describes. Refuses bytes that do not decode, a configuration
    /// that does not validate, and the rapier settings and counts this world never has
    /// ([`WorldError`] says which). Rapier's own indices are not checked (they are its private
    /// fields), so restore only bytes this crate wrote: the replay restores a recorded snapshot
    /// only when it hashes to a state the replay itself reached (`analysis::replay`).
    pub fn restore(bytes: &[u8]) -> Result<World, WorldError> {
        let bad = |e: bincode::Error| WorldError::BadSnapshot {
            reason: e.to_string(),
        };
        // Peek at the version first so an unknown layout gets a precise error.
        let version: u32 = bincode::deserialize(bytes).map_err(bad)?;
        let (config, state) = match version {
            SNAPSHOT_VERSION => {
                let s: SnapshotOwned = bincode::deserialize(bytes).map_err(bad)?;
                if s.config.hand_command == HandCommand::Accumulated {
                    // Written only as layout 1: a layout-2 snapshot that says so was not made
                    // by this world, and re-snapshotting it would not give its bytes.
                    return Err(WorldError::BadSnapshot {
                        reason: "layout 2 with the accumulated hand command".into(),
                    });
                }
                (s.config, s.state)
            }
            SNAPSHOT_VERSION_ACCUMULATED => {
                let s: SnapshotOwnedLayout1 = bincode::deserialize(bytes).map_err(bad)?;
                (s.config.into_config(), s.state)
            }
            found => {
                return Err(WorldError::SnapshotVersion {
                    found,
                    supported: SNAPSHOT_VERSION,
                })
            }
        };
        config.validate()?;
        // The engine's own parameters travel in the snapshot beside the configuration that
        // gives them: a snapshot whose parameters are not its configuration's was not made by
        // this world, and a hostile one (a solver iteration count in the billions) would hang
        // the first step.
        let params = &state.physics.integration_parameters;
        let expected = engine_parameters(&config);
        if *params != expected || state.physics.gravity != GRAVITY {
            return Err(WorldError::BadSnapshot {
                reason: engine_parameters_differ(params, &expected, state.physics.gravity),
            });
        }
        // Likewise the bodies' own solver settings (extra iterations, CCD), which this world
        // never sets, and the number of bodies, colliders and joints it builds.
        if let Some(reason) = foreign_bodies(&state.physics, config.n_blocks) {
            return Err(WorldError::BadSnapshot { reason });
        }
        if state.blocks.len() != config.n_blocks
            || state
                .blocks
                .iter()
                .any(|&b| state.physics.bodies.get(b).is_none())
        {
            return Err(WorldError::BadSnapshot {
                reason: "block bodies do not match the configuration".into(),
            });
        }
        // The gripper's bodies and joints must be there too: stepping and observing index
        // them directly.
        let bodies = &state.physics.bodies;
        if bodies.get(state.hand).is_none()
            || state.fingers.iter().any(|&f| bodies.get(f).is_none())
            || state
                .finger_joints
                .iter()
                .any(|&j| state.physics.impulse_joints.get(j).is_none())
        {
            return Err(WorldError::BadSnapshot {
                reason: "the gripper's bodies or joints are missing".into(),
            });
        }
        Ok(World { config, state })
    }
}

/// Gravity (m/s^2), z up.
const GRAVITY: Vector = Vector::new(0.0, 0.0, -9.81);

/// Rapier's integration parameters for a configuration: the engine step of `0.04 / substeps`
/// seconds, the solver iterations, the length unit, the friction model; rapier's defaults for
/// the rest.
fn engine_parameters(config: &WorldConfig) -> rapier3d::dynamics::IntegrationParameters {
    let mut p = rapier3d::dynamics::IntegrationParameters {
        dt: CONTROL_DT_SECS / config.substeps as f32,
        num_solver_iterations: config.solver_iterations.max(1),
        length_unit: config.length_unit_m,
        ..Default::default()
    };
    if config.coulomb_friction {
        p.friction_model = rapier3d::dynamics::FrictionModel::Coulomb;
    }
    p
}

/// What a snapshot's bodies have that this world's never do, if anything: other counts of
/// bodies (n blocks, the hand, 2 fingers), colliders (those and the table and floor, less the
/// hand) and joints (2), or a body with extra solver iterations or CCD.
fn foreign_bodies(physics: &PhysicsWorld, n_blocks: usize) -> Option<String> {
    let counts = (
        physics.bodies.len(),
        physics.colliders.len(),
        physics.impulse_joints.len(),
        physics.multibody_joints.iter().count(),
    );
    if counts != (n_blocks + 3, n_blocks + 4, 2, 0) {
        return Some(format!(
            "the snapshot's physics has {} bodies, {} colliders, {} joints and {} multibody \
             joints where {n_blocks} blocks have {}, {}, 2 and 0",
            counts.0,
            counts.1,
            counts.2,
            counts.3,
            n_blocks + 3,
            n_blocks + 4
        ));
    }
    physics.bodies.iter().find_map(|(_, b)| {
        let extra = (
            b.additional_solver_iterations(),
            b.additional_pgs_iterations(),
        );
        if extra != (0, 0) {
            Some(format!(
                "the snapshot's physics has a body with {} additional solver iterations and {} \
                 additional PGS iterations, which this world never gives",
                extra.0, extra.1
            ))
        } else if b.is_ccd_enabled() || b.soft_ccd_prediction() != 0.0 {
            Some("the snapshot's physics has a body with CCD, which this world never gives".into())
        } else {
            None
        }
    })
}

/// What a snapshot's engine parameters have that its configuration does not give.
fn engine_parameters_differ(
    found: &rapier3d::dynamics::IntegrationParameters,
    expected: &rapier3d::dynamics::IntegrationParameters,
    gravity: Vector,
) -> String {
    let what = if found.num_solver_iterations != expected.num_solver_iterations {
        format!(
            "{} solver iterations where its configuration gives {}",
            found.num_solver_iterations, expected.num_solver_iterations
        )
    } else if found.dt.to_bits() != expected.dt.to_bits() {
        format!(
            "an engine step of {} s where its configuration gives {} s",
            found.dt, expected.dt
        )
    } else if gravity != GRAVITY {
        format!(
            "gravity {:?} m/s^2 where the world has {:?}",
            v3(gravity),
            v3(GRAVITY)
        )
    } else {
        format!("engine parameters {found:?} where its configuration gives {expected:?}")
    };
    format!("the snapshot's physics has {what}")
}

/// The blake3 world hash of snapshot bytes ([`World::state_hash`]).
pub fn snapshot_blake3(bytes: &[u8]) -> [u8; 32] {
    *blake3::hash(bytes).as_bytes()
}

/// The XXH3-128 world hash of snapshot bytes, big-endian ([`World::state_xxh3`]).
pub fn snapshot_xxh3(bytes: &[u8]) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(bytes).to_be_bytes()
}

fn v3(v: Vector) -> [f32; 3] {
    [v.x, v.y, v.z]
}

fn finger_openings(st: &WorldState) -> [f32; 2] {
    let hand_y = st.physics.bodies[st.hand].translation().y;
    let f0 = st.physics.bodies[st.fingers[0]].translation().y;
    let f1 = st.physics.bodies[st.fingers[1]].translation().y;
    [f0 - hand_y - PAD_HALF_M[1], hand_y - f1 - PAD_HALF_M[1]]
}

fn finger_velocities(st: &WorldState) -> [f32; 2] {
    let hand_vy = st.physics.bodies[st.hand].linvel().y;
    let v0 = st.physics.bodies[st.fingers[0]].linvel().y;
    let v1 = st.physics.bodies[st.fingers[1]].linvel().y;
    [v0 - hand_vy, hand_vy - v1]
}

/// Roll, pitch, yaw (x, y, z; extrinsic x then y then z) of a unit quaternion [x, y, z, w],
/// computed with libm so the bits do not depend on the platform's math library.
pub fn quat_to_euler(q: [f32; 4]) -> [f32; 3] {
    let [x, y, z, w] = q.map(f64::from);
    let roll = libm::atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
    let sinp = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0);
    let pitch = libm::asin(sinp);
    let yaw = libm::atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
    [roll as f32, pitch as f32, yaw as f32]
}

/// Whether a block centre is below the table top: it has fallen off.
pub fn is_fallen(p: [f32; 3]) -> bool {
    p[2] < TABLE_TOP_Z_M
}

#[cfg(test)]
mod determinism_tests {
    //! The world's determinism contracts: every trace's replay rests on them.

    use super::*;

    /// blake3 of the snapshot after [`golden_run`], for each hand command. Any change to the
    /// world's physics, its configuration defaults, the reset or the snapshot layout changes
    /// them; when that is intended, set them to the hashes printed by
    /// `golden_world_hash_is_unchanged`. The accumulated command's hash is the one minted
    /// before the relative command existed: layout 1 must keep writing those bytes.
    const GOLDEN_WORLD_HASHES: &[(HandCommand, &str)] = &[
        (
            HandCommand::Accumulated,
            "2138855fd20874cee93fb3da9528ce24d2cf7a3fcea9f6286a75c97889f4863f",
        ),
        (
            HandCommand::RelativeToHand,
            "514add9d94c5507a1302728a12ac9502aa4fad6a257ab7dd229183eb1851ce0d",
        ),
    ];

    const STEPS: usize = 200;

    fn random_action(rng: &mut Rng) -> [f32; 4] {
        [
            rng.range_f32(-1.0, 1.0),
            rng.range_f32(-1.0, 1.0),
            rng.range_f32(-1.0, 1.0),
            rng.range_f32(-1.0, 1.0),
        ]
    }

    fn actions(seed: u64, n: usize) -> Vec<[f32; 4]> {
        let mut rng = Rng::new(seed);
        (0..n).map(|_| random_action(&mut rng)).collect()
    }

    fn world(n_blocks: usize, reset_seed: u64) -> World {
        let config = WorldConfig {
            n_blocks,
            ..WorldConfig::default()
        };
        World::new(&config, ResetKind::Semantic, reset_seed).expect("a valid world")
    }

    /// The first step at which two snapshot sequences differ, for a readable failure.
    fn first_difference(a: &[Vec<u8>], b: &[Vec<u8>]) -> Option<usize> {
        a.iter().zip(b).position(|(x, y)| x != y)
    }

    #[test]
    fn same_seed_and_actions_give_identical_snapshots_at_every_step() {
        let acts = actions(11, STEPS);
        let mut a = world(5, 42);
        let mut b = world(5, 42);
        assert!(a.snapshot() == b.snapshot(), "reset snapshots differ");
        // Lockstep, so any state shared between worlds (a global, a cache) would show.
        for (t, &action) in acts.iter().enumerate() {
            a.step(action);
            b.step(action);
            assert!(
                a.snapshot() == b.snapshot(),
                "snapshots differ after step {t} (0-based) of identical worlds"
            );
            assert_eq!(a.steps(), t as u64 + 1);
        }
    }

    #[test]
    fn another_thread_gives_the_same_snapshots() {
        let run = || {
            let mut w = world(5, 42);
            actions(11, STEPS)
                .into_iter()
                .map(|a| {
                    w.step(a);
                    w.snapshot()
                })
                .collect::<Vec<_>>()
        };
        let here = run();
        let there = std::thread::spawn(run).join().expect("the thread ran");
        assert_eq!(
            first_difference(&here, &there),
            None,
            "first step whose snapshot differs between threads"
        );
    }

    #[test]
    fn restored_snapshot_steps_on_byte_identically() {
        const K: usize = 60;
        let acts = actions(5, STEPS);
        let mut original = world(5, 9);
        for &a in &acts[..K] {
            original.step(a);
        }
        let saved = original.snapshot();
        let mut restored = World::restore(&saved).expect("a snapshot restores");
        assert!(
            restored.snapshot() == saved,
            "restore then snapshot is not the identity"
        );
        assert_eq!(restored.steps(), K as u64);
        assert_eq!(restored.config(), original.config());
        for (t, &a) in acts.iter().enumerate().skip(K) {
            original.step(a);
            restored.step(a);
            assert!(
                original.snapshot() == restored.snapshot(),
                "restored world parts from the original after step {t} (snapshot at {K})"
            );
        }
        assert_eq!(original.observation(), restored.observation());
        assert_eq!(original.state_hash(), restored.state_hash());
    }

    /// Replay steps a rebuilt reset in place of restoring the start record's snapshot
    /// (`analysis::replay::rebuild_start`); traces are also restored from that snapshot (the
    /// rerun scenes, `bench replay`'s stepping). Both must give the same world: a reset holds
    /// nothing outside its snapshot that changes how it steps (the joint set's pending events
    /// from building the fingers, for one, are not serialised).
    #[test]
    fn restored_reset_steps_on_like_the_fresh_one() {
        for command in [HandCommand::RelativeToHand, HandCommand::Accumulated] {
            for kind in [
                ResetKind::Semantic,
                ResetKind::Stacked { height: 3 },
                ResetKind::SemanticClearOfStart,
            ] {
                let config = WorldConfig {
                    hand_command: command,
                    ..WorldConfig::default()
                };
                let mut fresh = World::new(&config, kind, 21).expect("a valid world");
                let mut restored = World::restore(&fresh.snapshot()).expect("a reset restores");
                for (t, a) in actions(13, 120).into_iter().enumerate() {
                    fresh.step(a);
                    restored.step(a);
                    assert!(
                        fresh.snapshot() == restored.snapshot(),
                        "{command}, {kind:?}: the restored reset parts from the fresh one at \
                         step {t}"
                    );
                }
            }
        }
    }

    #[test]
    fn restore_of_garbage_or_truncated_snapshot_is_an_error() {
        let mut w = world(3, 1);
        for a in actions(2, 10) {
            w.step(a);
        }
        let snapshot = w.snapshot();
        let len = snapshot.len();

        let mut rng = Rng::new(77);
        let mut garbage: Vec<(String, Vec<u8>)> = vec![
            ("empty".into(), Vec::new()),
            ("three bytes".into(), vec![1, 0, 0]),
            ("0xff x 64".into(), vec![0xff; 64]),
            ("zeros".into(), vec![0; len]),
        ];
        for n in [4usize, 16, 100, 1000, len] {
            let bytes: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
            garbage.push((format!("{n} random bytes"), bytes.clone()));
            // The right version, then noise: gets past the version check.
            let mut versioned = SNAPSHOT_VERSION.to_le_bytes().to_vec();
            versioned.extend_from_slice(&bytes);
            garbage.push((format!("version then {n} random bytes"), versioned));
        }
        for (what, bytes) in &garbage {
            assert!(
                World::restore(bytes).is_err(),
                "restore of {what} did not fail"
            );
        }

        // Every prefix a cut could leave (sampled), down to nothing.
        let mut cuts: Vec<usize> = (0..len).step_by((len / 200).max(1)).collect();
        cuts.extend([len - 1, len - 4, len - 8, 4, 5]);
        for cut in cuts {
            assert!(
                World::restore(&snapshot[..cut]).is_err(),
                "restore of the first {cut} of {len} snapshot bytes did not fail"
            );
        }

        // Another layout version is refused by name.
        let mut other = snapshot.clone();
        other[..4].copy_from_slice(&(SNAPSHOT_VERSION + 1).to_le_bytes());
        assert!(matches!(
            World::restore(&other),
            Err(WorldError::SnapshotVersion { found, supported })
                if found == SNAPSHOT_VERSION + 1 && supported == SNAPSHOT_VERSION
        ));
        // And the untouched snapshot still restores.
        assert!(World::restore(&snapshot).is_ok());
    }

    #[test]
    fn observation_is_10_plus_15n_finite_values() {
        for n in 2..=6 {
            let mut w = world(n, 100 + n as u64);
            assert_eq!(w.observation().len(), 10 + 15 * n, "{n} blocks at reset");
            assert_eq!(w.config().obs_len(), 10 + 15 * n);
            for a in actions(n as u64, 50) {
                w.step(a);
            }
            let obs = w.observation();
            assert_eq!(obs.len(), 10 + 15 * n, "{n} blocks after 50 steps");
            if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
                panic!("{n} blocks: observation[{i}] = {} after 50 steps", obs[i]);
            }
            let mut buf = vec![f32::NAN; w.config().obs_len()];
            w.observation_into(&mut buf);
            assert!(buf
                .iter()
                .zip(&obs)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn non_finite_actions_count_as_zero() {
        let mut a = world(4, 3);
        let mut b = world(4, 3);
        a.step([f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
        b.step([0.0; 4]);
        assert!(a.snapshot() == b.snapshot());
    }

    #[test]
    fn state_hashes_are_of_the_snapshot() {
        // Worlds of different sizes in turn on one thread: the reused encoding buffer must
        // hold exactly the current snapshot (a longer one before must not leave bytes behind).
        let mut big = world(5, 8);
        let mut small = world(2, 9);
        for a in actions(8, 20) {
            big.step(a);
            small.step(a);
            for w in [&big, &small, &big] {
                let snapshot = w.snapshot();
                assert_eq!(w.state_hash(), *blake3::hash(&snapshot).as_bytes());
                let xxh3 = xxhash_rust::xxh3::xxh3_128(&snapshot);
                assert_eq!(w.state_xxh3(), xxh3.to_be_bytes());
            }
        }
    }

    /// 100 random steps of the default 5-block world from a fixed reset, under `command`.
    fn golden_run(command: HandCommand) -> World {
        let config = WorldConfig {
            hand_command: command,
            ..WorldConfig::default()
        };
        let mut w = World::new(&config, ResetKind::Semantic, 2024).expect("a valid world");
        for a in actions(99, 100) {
            w.step(a);
        }
        w
    }

    #[test]
    fn golden_world_hash_is_unchanged() {
        for &(command, golden) in GOLDEN_WORLD_HASHES {
            let got = crate::hex(blake3::hash(&golden_run(command).snapshot()).as_bytes(), "");
            assert!(
                got == golden,
                "the world's bits changed under the {command} hand command: if intended, set \
                 its entry of GOLDEN_WORLD_HASHES in src/sim/world.rs to {got}"
            );
        }
    }

    #[test]
    fn each_hand_command_writes_its_layout_and_restores_to_itself() {
        for (command, version) in [
            (HandCommand::Accumulated, SNAPSHOT_VERSION_ACCUMULATED),
            (HandCommand::RelativeToHand, SNAPSHOT_VERSION),
        ] {
            let w = golden_run(command);
            let bytes = w.snapshot();
            assert_eq!(w.snapshot_version(), version);
            assert_eq!(bytes[..4], version.to_le_bytes(), "{command}: layout tag");
            let restored = World::restore(&bytes).expect("restores");
            assert_eq!(restored.config().hand_command, command);
            assert!(
                restored.snapshot() == bytes,
                "{command}: restore then snapshot"
            );
        }
    }

    #[test]
    fn layout_2_snapshot_claiming_the_accumulated_command_is_refused() {
        let w = golden_run(HandCommand::Accumulated);
        let forged = bincode::serialize(&SnapshotRef {
            version: SNAPSHOT_VERSION,
            config: w.config(),
            state: &w.state,
        })
        .unwrap();
        assert!(matches!(
            World::restore(&forged),
            Err(WorldError::BadSnapshot { .. })
        ));
    }

    #[test]
    fn relative_command_starts_from_the_hand_and_hides_no_target() {
        let mut w = world(3, 4);
        assert_eq!(w.config().hand_command, HandCommand::RelativeToHand);
        // Full speed along +x for a few steps (the workspace ends 0.21 m ahead): the hand lags
        // its target.
        for _ in 0..3 {
            w.step([1.0, 0.0, 0.0, 0.0]);
        }
        let grip = w.grip_position();
        assert_eq!(w.command_origin(), grip);
        // The next target is the hand plus the displacement, whatever the previous target was.
        w.step([0.0, 0.5, 0.0, 0.0]);
        let t = w.hand_target();
        assert_eq!(
            t,
            [grip[0], grip[1] + 0.5 * w.config().action_scale_m, grip[2]]
        );
        // Under the accumulated command the same actions leave a target ahead of the hand.
        let mut a = World::new(
            &WorldConfig {
                n_blocks: 3,
                hand_command: HandCommand::Accumulated,
                ..WorldConfig::default()
            },
            ResetKind::Semantic,
            4,
        )
        .unwrap();
        for _ in 0..3 {
            a.step([1.0, 0.0, 0.0, 0.0]);
        }
        let lead = a.hand_target()[0] - a.grip_position()[0];
        assert!(lead > 0.01, "accumulated target leads the hand by {lead} m");
        assert_eq!(a.command_origin(), a.hand_target());
    }

    #[test]
    fn relative_command_at_full_action_moves_the_hand_about_3_cm_per_step() {
        // docs/departures.md#hand-command quotes this: the hand starts each step from where it
        // is and lags the reference, so it covers less than the 5 cm commanded.
        let mut w = world(2, 4);
        w.step([0.0, 1.0, 0.0, 0.0]);
        w.step([0.0, 1.0, 0.0, 0.0]);
        let before = w.grip_position()[1];
        w.step([0.0, 1.0, 0.0, 0.0]);
        let moved = w.grip_position()[1] - before;
        assert!((0.029..0.033).contains(&moved), "moved {moved} m in a step");
    }

    #[test]
    fn recorded_config_without_the_hand_command_reads_as_accumulated() {
        let mut json: serde_json::Value = serde_json::to_value(WorldConfig::default()).unwrap();
        json.as_object_mut().unwrap().remove("hand_command");
        let old = WorldConfig::from_recorded_json(&json.to_string()).unwrap();
        assert_eq!(old.hand_command, HandCommand::Accumulated);
        let new_json = serde_json::to_string(&WorldConfig::default()).unwrap();
        let new = WorldConfig::from_recorded_json(&new_json).unwrap();
        assert_eq!(new, WorldConfig::default());
    }

    /// Each refusal of `World::restore` beyond the decoding, by the edit that trips it: the
    /// engine's parameters and gravity against the configuration's, the bodies' solver
    /// settings, and the counts of bodies and colliders. The reason names the value.
    #[test]
    fn a_snapshot_with_physics_this_world_never_has_is_refused_naming_it() {
        type Edit = fn(&mut PhysicsWorld);
        let edits: [(&str, Edit, &str); 7] = [
            (
                "solver iterations",
                |p| p.integration_parameters.num_solver_iterations = 1_000_000_000,
                "1000000000 solver iterations where its configuration gives",
            ),
            (
                "engine step",
                |p| p.integration_parameters.dt *= 2.0,
                "an engine step of",
            ),
            (
                "gravity",
                |p| p.gravity = Vector::new(0.0, 0.0, 9.81),
                "gravity [0.0, 0.0, 9.81] m/s^2",
            ),
            (
                "another engine parameter",
                |p| p.integration_parameters.max_ccd_substeps = 1000,
                "engine parameters",
            ),
            (
                "PGS iterations",
                |p| {
                    let h = p.bodies.iter().next().unwrap().0;
                    p.bodies[h].set_additional_pgs_iterations(7);
                },
                "7 additional PGS iterations",
            ),
            (
                "CCD",
                |p| {
                    let h = p.bodies.iter().next().unwrap().0;
                    p.bodies[h].enable_ccd(true);
                },
                "a body with CCD",
            ),
            (
                "an extra body",
                |p| {
                    p.bodies
                        .insert(rapier3d::dynamics::RigidBodyBuilder::dynamic().build());
                },
                "7 bodies",
            ),
        ];
        for (what, edit, reason) in edits {
            let mut w = world(3, 1);
            edit(w.physics_mut());
            let refused = World::restore(&w.snapshot()).err();
            let message = refused.map(|e| e.to_string()).unwrap_or_default();
            assert!(message.contains(reason), "{what}: {message:?}");
        }
    }
}

#[cfg(test)]
mod reset_tests {
    use super::*;
    use crate::sim::goals::{self, GoalLayout};

    #[test]
    fn semantic_reset_is_never_stacked_and_keeps_the_minimum_distance() {
        let config = WorldConfig::default();
        for seed in 0..200 {
            let p = reset_positions(&config, ResetKind::Semantic, &mut Rng::new(seed)).unwrap();
            for (i, a) in p.iter().enumerate() {
                assert_eq!(a[2], BLOCK_REST_Z_M);
                for b in &p[i + 1..] {
                    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                    assert!(d >= RESET_MIN_DIST_M, "seed {seed}: blocks {d} m apart");
                }
            }
        }
    }

    #[test]
    fn clear_of_start_reset_keeps_block_0_away_from_the_gripper_and_the_spacing() {
        let config = WorldConfig::default();
        let [sx, sy, _] = config.gripper_start_m;
        let mut near_without = 0;
        for seed in 0..200 {
            let p = reset_positions(
                &config,
                ResetKind::SemanticClearOfStart,
                &mut Rng::new(seed),
            )
            .unwrap();
            let d0 = ((p[0][0] - sx).powi(2) + (p[0][1] - sy).powi(2)).sqrt();
            assert!(d0 >= goals::BASE_CLEAR_OF_START_XY_M, "seed {seed}: {d0}");
            for (i, a) in p.iter().enumerate() {
                assert_eq!(a[2], BLOCK_REST_Z_M);
                for b in &p[i + 1..] {
                    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                    assert!(d >= RESET_MIN_DIST_M, "seed {seed}: blocks {d} m apart");
                }
            }
            let q = reset_positions(&config, ResetKind::Semantic, &mut Rng::new(seed)).unwrap();
            let e0 = ((q[0][0] - sx).powi(2) + (q[0][1] - sy).powi(2)).sqrt();
            near_without += (e0 < goals::BASE_CLEAR_OF_START_XY_M) as usize;
            if e0 >= goals::BASE_CLEAR_OF_START_XY_M {
                assert_eq!(p, q, "seed {seed}: a first draw that is clear is kept");
            }
        }
        assert!(
            near_without > 20,
            "the plain reset puts block 0 near the start"
        );
        let kind = ResetKind::SemanticClearOfStart;
        assert_eq!(kind.label(), "semantic:clear-of-start");
        assert_eq!(ResetKind::parse(&kind.label()), Some(kind));
    }

    #[test]
    fn stacked_reset_stands_as_a_stack() {
        let config = WorldConfig::default();
        let layout = GoalLayout::new(5).unwrap();
        for height in 2..=5 {
            let mut world =
                World::new(&config, ResetKind::Stacked { height }, 40 + height as u64).unwrap();
            // Gripper idle and open for a second: the stack must stay up.
            for _ in 0..25 {
                world.step([0.0, 0.0, 0.0, 0.0]);
            }
            let achieved = goals::semantic_achieved(layout, &world.block_positions());
            let above = achieved[layout.n_close()..]
                .iter()
                .filter(|&&v| v > 0.0)
                .count();
            assert_eq!(
                above,
                height - 1,
                "a stack of {height} has {} above relations",
                height - 1
            );
        }
    }

    #[test]
    fn bad_stack_height_is_an_error() {
        let config = WorldConfig {
            n_blocks: 3,
            ..WorldConfig::default()
        };
        assert!(matches!(
            World::new(&config, ResetKind::Stacked { height: 4 }, 0),
            Err(WorldError::StackHeight { .. })
        ));
        assert_eq!(
            ResetKind::parse(&ResetKind::Stacked { height: 3 }.label()),
            Some(ResetKind::Stacked { height: 3 })
        );
    }

    #[test]
    fn out_of_range_config_is_refused() {
        let bad = WorldConfig {
            substeps: 100_000,
            ..WorldConfig::default()
        };
        assert!(matches!(bad.validate(), Err(WorldError::Substeps { .. })));
        let bad = WorldConfig {
            hand_response_secs: f32::NAN,
            ..WorldConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(WorldError::OutOfRange {
                field: "hand_response_secs",
                ..
            })
        ));
    }
}

#[cfg(test)]
mod contact_tests {
    use super::*;

    /// Drives the grip point towards `target` with the finger command `fingers` for up to
    /// `steps` control steps (proportional actions, clipped to [-1, 1]).
    fn drive(w: &mut World, target: [f32; 3], fingers: f32, steps: usize) {
        for _ in 0..steps {
            let g = w.grip_position();
            let scale = w.config().action_scale_m;
            let a: [f32; 3] =
                std::array::from_fn(|i| ((target[i] - g[i]) / scale).clamp(-1.0, 1.0));
            w.step([a[0], a[1], a[2], fingers]);
        }
    }

    #[test]
    fn open_fingers_lowered_around_a_block_and_closed_lift_it() {
        let config = WorldConfig {
            n_blocks: 2,
            ..WorldConfig::default()
        };
        let z = BLOCK_REST_Z_M;
        let mut w = World::with_blocks(&config, &[[1.30, 0.75, z], [1.30, 1.00, z]]);
        drive(&mut w, [1.30, 0.75, 0.50], 1.0, 15);
        drive(&mut w, [1.30, 0.75, z], 1.0, 15);
        drive(&mut w, [1.30, 0.75, z], -1.0, 10);
        drive(&mut w, [1.30, 0.75, 0.55], -1.0, 20);
        let p = w.block_positions()[0];
        assert!(p[2] > z + 0.08, "block 0 is lifted: {p:?}");
    }
}
