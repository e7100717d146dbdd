//! The payloads between the host and an agent: `#[repr(C)]`, plain little-endian numbers,
//! explicit padding, fixed-capacity arrays with a count, pinned versioned type names.
//! The in-process simulator fills and reads the very same types, so a distributed lockstep run
//! and `columba sim` execute the same arithmetic on the same bits. Layouts: `docs/wire.md`.
#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// The protocol version in every view and command: bumped whenever a layout below changes (the
/// type names carry the layout's number) or the meaning of a field does (4: rule bits 11–13 and
/// bit 2 of `temp_blocked`, the arrival and trap rules, on layouts v3; 5: a hello carries the
/// run's secret; 8: views and commands travel in per-agent batches, `batch`). The host rejects
/// commands and hellos of another version, an agent batches of another.
pub const WIRE_VERSION: u32 = 9;
/// [`Command::tick`] of the hello an agent sends once its ports exist.
pub const READY_TICK: u64 = u64::MAX;
/// A run's secret (128 random bits): an agent proves with it in its hello that it belongs to the
/// run ([`Command::hello`]).
pub type Secret = [u8; 16];
/// [`View::tick`] of the view that tells an agent to exit.
pub const STOP_TICK: u64 = u64::MAX;
/// Capacity of [`View::neighbours`] (the K_max nearest within R_comm).
pub const MAX_NEIGHBOURS: usize = 32;
/// Capacity of [`View::extra_leaders`] (leaders that are not among the neighbours).
pub const MAX_LEADERS: usize = 64;
/// Capacity of [`View::obstacles`] (obstacles within R_sense, nearest first).
pub const MAX_OBSTACLES: usize = 64;
/// Ring of distances to the target, one per control tick, for the Stalled test (docs/model.md §4).
pub const STALL_SLOTS: usize = 128;

/// [`Body::flags`]: the UAV is informed (knows the target).
pub const FLAG_INFORMED: u32 = 1;
/// [`Body::flags`]: the UAV was in hierarchical mode at its last command.
pub const FLAG_MODE_H: u32 = 2;
/// [`Body::flags`]: the UAV's agent is lost: a body to avoid, never a leader.
pub const FLAG_LOST: u32 = 4;
/// [`Body::flags`]: this neighbour is one of the viewer's leaders (better rank, in range).
pub const FLAG_LEADER: u32 = 8;

/// The state of one UAV as another UAV (or itself) sees it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.Body.v1"))]
pub struct Body {
    pub id: u32,
    /// 1 = top.
    pub rank: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
    pub _pad: u32,
    /// Position (m, ENU).
    pub pos: [f64; 3],
    /// Velocity (m/s, ENU).
    pub vel: [f64; 3],
    /// Airspeed V (m/s; the horizontal speed for the point-mass model).
    pub speed: f64,
    /// Heading ψ (rad, from +x toward +y).
    pub heading: f64,
}

/// [`ObstacleWire::kind`]: vertical cylinder, `a = [x, y, 0]`, `b = [radius, height, 0]`.
pub const OBSTACLE_CYLINDER: u32 = 0;
/// [`ObstacleWire::kind`]: axis-aligned box, `a = min`, `b = max`.
pub const OBSTACLE_BOX: u32 = 1;

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.Obstacle.v1"))]
pub struct ObstacleWire {
    /// Index of the obstacle in the scenario (stable over the run).
    pub id: u32,
    pub kind: u32,
    pub a: [f64; 3],
    pub b: [f64; 3],
}

/// The viewer's own parameters: its type, rank and (if informed) the mission target.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.OwnParams.v1"))]
pub struct OwnParams {
    pub v_min: f64,
    pub v_max: f64,
    /// ψ̇_max (rad/s).
    pub turn_rate: f64,
    /// ż_max (m/s).
    pub climb_max: f64,
    pub r_sense: f64,
    /// Mission target T (m); meaningful when `informed` is 1.
    pub target: [f64; 3],
    pub informed: u32,
    pub rank: u32,
}

/// [`ControllerParams::rules`] bits: the [SCALE] rules that are on.
pub mod rule {
    pub const FT_MAX: u32 = 1 << 0;
    pub const FORMATION_INCLUDES_LEADERS: u32 = 1 << 1;
    pub const INFORMED_ATTRACTION_SCALE: u32 = 1 << 2;
    pub const INFORMED_TURN_ANGLE: u32 = 1 << 3;
    pub const LEAD_SPEED_MARGIN: u32 = 1 << 4;
    pub const OBSTACLE_TANGENT: u32 = 1 << 5;
    /// Tangent side from the flow (own + mean neighbour velocity); off: own heading.
    pub const TANGENT_FLOW: u32 = 1 << 6;
    pub const OBSTACLE_LOOKAHEAD: u32 = 1 << 7;
    pub const COLLISION_LOOKAHEAD: u32 = 1 << 8;
    /// docs/scale.md: a pull toward the target from behind turns, not brakes.
    pub const TARGET_TURN: u32 = 1 << 9;
    /// docs/scale.md: a UAV that lost every leader flies to where its leaders should be now.
    pub const REJOIN: u32 = 1 << 10;
    /// docs/scale.md: the obstacle look-ahead pushes to one side of the heading, not per obstacle.
    pub const LOOKAHEAD_ONE_SIDE: u32 = 1 << 11;
    /// docs/scale.md: a temporary target whose segment is blocked walks to a visible side point.
    pub const TEMP_TARGET_WALK: u32 = 1 << 12;
    /// docs/scale.md: the speed command is the desired velocity along the heading, not its magnitude.
    pub const SPEED_ALONG_HEADING: u32 = 1 << 13;
    /// docs/scale.md: a fixed-wing command that leaves no way out of the sensed obstacles is
    /// replaced by the escape (`model::safety`).
    pub const SAFETY: u32 = 1 << 14;
    /// docs/scale.md `safety_dead_end` (with [`SAFETY`]).
    pub const SAFETY_DEAD_END: u32 = 1 << 15;
    /// docs/scale.md `safety_turn_opening` (with [`SAFETY`]).
    pub const SAFETY_TURN_OPENING: u32 = 1 << 16;
    /// docs/scale.md `safety_unknown_slow` (with [`SAFETY`]).
    pub const SAFETY_UNKNOWN_SLOW: u32 = 1 << 17;
    /// docs/scale.md `safety_graded` (with [`SAFETY`]).
    pub const SAFETY_GRADED: u32 = 1 << 18;
}

/// [`ControllerParams::variant`]: the full pigeon model (mode switch and temporary targets).
pub const VARIANT_PIGEON: u32 = 0;
/// Always egalitarian.
pub const VARIANT_EGALITARIAN: u32 = 1;
/// Always hierarchical.
pub const VARIANT_HIERARCHICAL: u32 = 2;
/// The full switch without temporary targets.
pub const VARIANT_NO_TEMP_TARGETS: u32 = 3;
/// The Olfati-Saber (2006) flocking baseline, algorithm 3 (`model::olfati`).
pub const VARIANT_OLFATI_SABER: u32 = 4;

/// [`ControllerParams::dynamics`] / [`Command::kind`]: fixed-wing autopilot setpoints.
pub const DYNAMICS_FIXED_WING: u32 = 0;
/// Point-mass force u (Eq. 1).
pub const DYNAMICS_POINT_MASS: u32 = 1;

/// The swarm-wide model parameters (docs/model.md §7), as the controller uses them (angles in rad).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.ControllerParams.v6"))]
pub struct ControllerParams {
    pub mass: f64,
    pub damping: f64,
    pub t_c: f64,
    pub t_h: f64,
    pub k_f: f64,
    pub r_desire: f64,
    pub r_comm: f64,
    pub k_t: f64,
    pub target_floor: f64,
    pub r_lim1: f64,
    pub r_lim2: f64,
    pub margin: f64,
    pub k_o: f64,
    pub k_c: f64,
    pub r_safe: f64,
    pub k_vn_e: f64,
    pub k_vn_h: f64,
    pub lambda: f64,
    pub k_ve: f64,
    pub v_ref: f64,
    pub k_he: f64,
    pub h_ref: f64,
    pub theta_turn: f64,
    pub t_hold: f64,
    pub t_stall: f64,
    pub stall_progress: f64,
    pub blocked_penalty: f64,
    pub dt_ctrl: f64,
    pub rho_min: f64,
    pub r_arrive: f64,
    pub w_h: f64,
    pub ft_max: f64,
    pub informed_attraction_scale: f64,
    pub informed_turn_angle: f64,
    pub lead_speed_margin: f64,
    pub obstacle_tangent_gain: f64,
    pub obstacle_lookahead_radii: f64,
    pub obstacle_lookahead_range: f64,
    pub collision_lookahead: f64,
    pub collision_lookahead_range: f64,
    pub collision_lookahead_floor: f64,
    /// The arrival and trap rules (docs/scale.md).
    pub target_turn_gain: f64,
    pub rejoin_horizon: f64,
    pub rejoin_course_time: f64,
    /// The safety rule (docs/scale.md): the clearance a way out keeps (m), its longest straight
    /// part (s) and the turn it must fly clear (rad).
    pub safety_margin: f64,
    pub safety_horizon: f64,
    pub safety_turn: f64,
    /// The separation (m) the safety rule's vertical resolution keeps between two UAVs.
    pub safety_separation: f64,
    /// The autopilot's speed and heading time constants τ_V, τ_ψ (s) of docs/model.md §5, which
    /// the safety rule predicts the UAV's turns with.
    pub tau_v: f64,
    pub tau_psi: f64,
    /// The altitude autopilot's time constants τ_a, τ_b (s) of docs/model.md §5: the safety
    /// rule's climb and descent hold the setpoint ż_max · (τ_a + τ_b) away, where the autopilot's
    /// steady vertical speed is ż_max.
    pub tau_a: f64,
    pub tau_b: f64,
    /// `rule::*` bits.
    pub rules: u32,
    /// `VARIANT_*`.
    pub variant: u32,
    /// `DYNAMICS_*`.
    pub dynamics: u32,
    /// Ticks in the Stalled window: round(t_stall / dt_ctrl) ≤ STALL_SLOTS.
    pub stall_ticks: u32,
    /// The parameters of the Olfati-Saber baseline (used when `variant` is VARIANT_OLFATI_SABER).
    pub olfati: OlfatiParams,
}

/// The parameters of the Olfati-Saber (2006) flocking baseline (the `[olfati_saber]` table of a
/// scenario; lengths in m, the σ-norm ones converted by the controller).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.OlfatiParams.v1"))]
pub struct OlfatiParams {
    /// ε of the σ-norm.
    pub epsilon: f64,
    /// h of the bump function ρ_h for α-agents (adjacency and φ_α).
    pub h_alpha: f64,
    /// h of the bump function ρ_h for β-agents.
    pub h_beta: f64,
    /// a, b of the uneven sigmoid φ (0 < a ≤ b).
    pub a: f64,
    pub b: f64,
    /// d: the desired α-α distance (m).
    pub d: f64,
    /// r: the α-α interaction range (m).
    pub r: f64,
    /// d': the desired distance to a β-agent (m).
    pub d_beta: f64,
    /// r': the β interaction range (m).
    pub r_beta: f64,
    pub c1_alpha: f64,
    pub c2_alpha: f64,
    pub c1_beta: f64,
    pub c2_beta: f64,
    pub c1_gamma: f64,
    pub c2_gamma: f64,
}

/// Controller state that persists between ticks. The agent returns it in every command and the
/// host echoes it in the next view, so an agent is a pure function of its view.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.ControllerState.v3"))]
pub struct ControllerState {
    /// 1 when in hierarchical mode.
    pub mode_h: u32,
    /// 1 when a temporary target is active.
    pub temp_active: u32,
    /// Bits: 1 when the active temporary target was chosen because the line to T was blocked;
    /// 2 when `temp_target_walk` moved it (`model::temp_target::TEMP_BLOCKED`, `TEMP_WALKED`).
    pub temp_blocked: u32,
    /// Number of valid entries in `sensed_prev`.
    pub n_sensed_prev: u32,
    /// Time of the last trigger 1, 2, 4 or 5 of the mode switch (s); −1e9 if none.
    pub t_last_trigger: f64,
    /// Start of the Stalled window (s).
    pub stall_window_start: f64,
    /// Active temporary target (m, horizontal).
    pub temp_target: [f64; 2],
    /// [SCALE] `rejoin_horizon` (docs/scale.md): when this UAV last had a leader in view (s;
    /// −1e9 if never), its leaders' mean position then and their course: their mean velocity
    /// averaged over `rejoin_course_time` (horizontal).
    pub lead_mem_t: f64,
    pub lead_mem_pos: [f64; 2],
    pub lead_mem_vel: [f64; 2],
    /// The safety rule's committed escape side when no way out is left: +1 left, −1 right, 0 none.
    pub escape_side: i32,
    pub _pad: u32,
    /// Distance to T at tick k in slot k mod stall_ticks.
    pub stall_hist: [f64; STALL_SLOTS],
    /// Ids of the obstacles sensed at the previous tick (for "newly sensed").
    pub sensed_prev: [u32; MAX_OBSTACLES],
}

/// Host → agent, one per UAV per tick: everything the controller may know.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.View.v6"))]
pub struct View {
    /// WIRE_VERSION.
    pub version: u32,
    /// The viewer's UAV id.
    pub uav: u32,
    /// Control tick k (t = k·dt_ctrl).
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    /// Host monotonic clock at publish (ns since the host's epoch).
    pub send_stamp_ns: u64,
    /// The incarnation the host expects to answer.
    pub incarnation: u32,
    pub n_neighbours: u32,
    pub n_extra_leaders: u32,
    pub n_obstacles: u32,
    pub own: Body,
    pub own_params: OwnParams,
    pub params: ControllerParams,
    pub state: ControllerState,
    /// The K_max nearest UAVs within R_comm (horizontal), nearest first, ties by id.
    pub neighbours: [Body; MAX_NEIGHBOURS],
    /// Leaders (better rank, within R_comm, best first, at most max_leaders in all) that are not
    /// among `neighbours` (those carry FLAG_LEADER).
    pub extra_leaders: [Body; MAX_LEADERS],
    /// Obstacles whose surface is within the viewer's R_sense (3-D), nearest first.
    pub obstacles: [ObstacleWire; MAX_OBSTACLES],
}

/// Agent → host, one per UAV per tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.Command.v4"))]
pub struct Command {
    pub version: u32,
    pub uav: u32,
    /// The view's tick this command answers.
    pub tick: u64,
    /// The agent's incarnation (the view's `incarnation`).
    pub incarnation: u32,
    /// `DYNAMICS_*`: which of the fields below is the command.
    pub kind: u32,
    /// Fixed-wing setpoints: speed V_c (m/s), heading ψ_c (rad), altitude h_c (m).
    pub v_c: f64,
    pub psi_c: f64,
    pub h_c: f64,
    /// Point-mass force u (N).
    pub u: [f64; 3],
    /// Agent monotonic clock when the view was read and when this command was sent (ns, CLOCK_MONOTONIC).
    pub recv_stamp_ns: u64,
    pub send_stamp_ns: u64,
    /// 1 when a temporary target was chosen at this tick (counted as an activation).
    pub activated: u32,
    /// `OVERRIDE_*` bits: which setpoints the safety rule replaced (nonzero: counted as an
    /// override).
    pub overridden: u32,
    pub state: ControllerState,
    /// The commanded force Σf (N) the controller computed, before the mapping to setpoints
    /// (control effort, a metric; the host does not act on it).
    pub force: [f64; 3],
}

/// [`Command::overridden`] bit: the safety rule replaced V_c and ψ_c (an obstacle's way out).
pub const OVERRIDE_COURSE: u32 = 1;
/// [`Command::overridden`] bit: the safety rule replaced h_c (a neighbour's vertical resolution).
pub const OVERRIDE_ALTITUDE: u32 = 2;

macro_rules! zeroed_ctor {
    ($($t:ty),*) => {$(
        impl $t {
            /// All fields zero (a valid value: every field is a plain number).
            pub fn zeroed() -> Self {
                // SAFETY: #[repr(C)] of integers and floats only; the all-zero pattern is valid.
                unsafe { std::mem::zeroed() }
            }
        }
    )*};
}
zeroed_ctor!(Body, ObstacleWire, OwnParams, OlfatiParams, ControllerParams, ControllerState, View, Command);

impl Command {
    /// The hello of UAV `uav` from incarnation `incarnation`: `tick` = [`READY_TICK`], and the
    /// run's `secret` in place of the stamps (bytes 0–7 little-endian in `recv_stamp_ns`, bytes
    /// 8–15 in `send_stamp_ns`).
    pub fn hello(uav: u32, incarnation: u32, secret: &Secret) -> Command {
        let mut c = Command::zeroed();
        c.version = WIRE_VERSION;
        c.uav = uav;
        c.tick = READY_TICK;
        c.incarnation = incarnation;
        (c.recv_stamp_ns, c.send_stamp_ns) = stamps_of(secret);
        c
    }
}

/// A secret as the two stamps of a hello ([`Command::hello`]).
pub fn stamps_of(secret: &Secret) -> (u64, u64) {
    let half = |k: usize| u64::from_le_bytes(secret[8 * k..8 * k + 8].try_into().expect("8 bytes"));
    (half(0), half(1))
}

impl Body {
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }
}

impl ControllerParams {
    pub fn rule(&self, bit: u32) -> bool {
        self.rules & bit != 0
    }
}

impl ControllerState {
    /// The state before the first tick.
    pub fn initial() -> Self {
        let mut s = Self::zeroed();
        s.t_last_trigger = -1e9;
        s.lead_mem_t = -1e9;
        s
    }

    /// Copies every field of `src` but the tail (`stall_hist`, `sensed_prev`: 1,280 of the
    /// state's 1,368 bytes), which only an informed UAV's controller touches (docs/model.md §4): an
    /// uninformed UAV's tail stays at its initial value, zero, the whole run.
    #[inline]
    pub fn copy_head_from(&mut self, src: &ControllerState) {
        // Exhaustive, so a new field cannot be forgotten here.
        let ControllerState {
            mode_h,
            temp_active,
            temp_blocked,
            n_sensed_prev,
            t_last_trigger,
            stall_window_start,
            temp_target,
            lead_mem_t,
            lead_mem_pos,
            lead_mem_vel,
            escape_side,
            _pad,
            stall_hist: _,
            sensed_prev: _,
        } = *src;
        self.mode_h = mode_h;
        self.temp_active = temp_active;
        self.temp_blocked = temp_blocked;
        self.n_sensed_prev = n_sensed_prev;
        self.t_last_trigger = t_last_trigger;
        self.stall_window_start = stall_window_start;
        self.temp_target = temp_target;
        self.lead_mem_t = lead_mem_t;
        self.lead_mem_pos = lead_mem_pos;
        self.lead_mem_vel = lead_mem_vel;
        self.escape_side = escape_side;
        self._pad = _pad;
    }

    /// Copies `src`, its tail only if `tail` ([`ControllerState::copy_head_from`] otherwise).
    #[inline]
    pub fn copy_from(&mut self, src: &ControllerState, tail: bool) {
        if tail {
            *self = *src;
        } else {
            self.copy_head_from(src);
        }
    }
}

impl Command {
    /// Copies `src`; of its controller state, the tail only if `tail` (see
    /// [`ControllerState::copy_head_from`]).
    #[inline]
    pub fn copy_from(&mut self, src: &Command, tail: bool) {
        let Command {
            version,
            uav,
            tick,
            incarnation,
            kind,
            v_c,
            psi_c,
            h_c,
            u,
            recv_stamp_ns,
            send_stamp_ns,
            activated,
            overridden,
            ref state,
            force,
        } = *src;
        self.version = version;
        self.uav = uav;
        self.tick = tick;
        self.incarnation = incarnation;
        self.kind = kind;
        self.v_c = v_c;
        self.psi_c = psi_c;
        self.h_c = h_c;
        self.u = u;
        self.recv_stamp_ns = recv_stamp_ns;
        self.send_stamp_ns = send_stamp_ns;
        self.activated = activated;
        self.overridden = overridden;
        self.force = force;
        self.state.copy_from(state, tail);
    }
}

impl View {
    pub fn neighbours(&self) -> &[Body] {
        &self.neighbours[..(self.n_neighbours as usize).min(MAX_NEIGHBOURS)]
    }
    pub fn extra_leaders(&self) -> &[Body] {
        &self.extra_leaders[..(self.n_extra_leaders as usize).min(MAX_LEADERS)]
    }
    pub fn obstacles(&self) -> &[ObstacleWire] {
        &self.obstacles[..(self.n_obstacles as usize).min(MAX_OBSTACLES)]
    }
    /// A heap-allocated zero view (views are ~13 kB; keep them off the stack).
    pub fn boxed() -> Box<View> {
        Box::new(View::zeroed())
    }

    /// What the controller reads of this view, borrowed.
    pub fn parts(&self) -> ViewRef<'_> {
        ViewRef {
            uav: self.uav,
            tick: self.tick,
            t: self.t,
            incarnation: self.incarnation,
            own: &self.own,
            own_params: &self.own_params,
            params: &self.params,
            neighbours: self.neighbours(),
            extra_leaders: self.extra_leaders(),
            obstacles: self.obstacles(),
        }
    }
}

/// A view as the controller reads it, borrowed: from a [`View`] ([`View::parts`]), or in place
/// from a record of a view batch (`batch::ViewBatchReader::next_ref`), so an agent reads its
/// views where the host wrote them. The controller state is not in it: the controller updates
/// the command's copy (`controller::control_on_state`).
#[derive(Debug, Clone, Copy)]
pub struct ViewRef<'a> {
    pub uav: u32,
    pub tick: u64,
    pub t: f64,
    pub incarnation: u32,
    pub own: &'a Body,
    pub own_params: &'a OwnParams,
    pub params: &'a ControllerParams,
    pub(crate) neighbours: &'a [Body],
    pub(crate) extra_leaders: &'a [Body],
    pub(crate) obstacles: &'a [ObstacleWire],
}

impl<'a> ViewRef<'a> {
    /// As [`View::neighbours`].
    pub fn neighbours(&self) -> &'a [Body] {
        self.neighbours
    }
    /// As [`View::extra_leaders`].
    pub fn extra_leaders(&self) -> &'a [Body] {
        self.extra_leaders
    }
    /// As [`View::obstacles`].
    pub fn obstacles(&self) -> &'a [ObstacleWire] {
        self.obstacles
    }
}

impl ObstacleWire {
    pub fn to_obstacle(&self) -> crate::geometry::Obstacle {
        use crate::math::{Vec2, Vec3};
        if self.kind == OBSTACLE_BOX {
            crate::geometry::Obstacle::Box { min: Vec3::from(self.a), max: Vec3::from(self.b) }
        } else {
            crate::geometry::Obstacle::Cylinder {
                center: Vec2::new(self.a[0], self.a[1]),
                radius: self.b[0],
                height: self.b[1],
            }
        }
    }

    pub fn from_obstacle(id: u32, o: &crate::geometry::Obstacle) -> Self {
        match *o {
            crate::geometry::Obstacle::Cylinder { center, radius, height } => {
                ObstacleWire { id, kind: OBSTACLE_CYLINDER, a: [center.x, center.y, 0.0], b: [radius, height, 0.0] }
            }
            crate::geometry::Obstacle::Box { min, max } => {
                ObstacleWire { id, kind: OBSTACLE_BOX, a: [min.x, min.y, min.z], b: [max.x, max.y, max.z] }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    fn numbered_state(base: f64) -> ControllerState {
        let mut s = ControllerState::zeroed();
        s.mode_h = 1;
        s.temp_active = 1;
        s.temp_blocked = 3;
        s.n_sensed_prev = 5;
        s.t_last_trigger = base + 1.0;
        s.stall_window_start = base + 2.0;
        s.temp_target = [base + 3.0, base + 4.0];
        s.lead_mem_t = base + 5.0;
        s.lead_mem_pos = [base + 6.0, base + 7.0];
        s.lead_mem_vel = [base + 8.0, base + 9.0];
        s.escape_side = base as i32 - 1;
        s._pad = base as u32 + 2;
        for (k, d) in s.stall_hist.iter_mut().enumerate() {
            *d = base + 100.0 + k as f64;
        }
        for (k, id) in s.sensed_prev.iter_mut().enumerate() {
            *id = base as u32 + 1000 + k as u32;
        }
        s
    }

    #[test]
    fn a_hello_carries_the_secret_little_endian_in_its_stamps() {
        let secret: Secret = std::array::from_fn(|k| k as u8 + 1);
        let c = Command::hello(7, 2, &secret);
        assert_eq!((c.version, c.uav, c.tick, c.incarnation), (WIRE_VERSION, 7, READY_TICK, 2));
        assert_eq!(c.recv_stamp_ns, 0x0807_0605_0403_0201);
        assert_eq!(c.send_stamp_ns, 0x100f_0e0d_0c0b_0a09);
        assert_eq!(stamps_of(&secret), (c.recv_stamp_ns, c.send_stamp_ns));
    }

    #[test]
    fn a_head_copy_copies_every_field_but_the_tail() {
        let src = numbered_state(0.0);
        let mut dst = numbered_state(50.0);
        dst.copy_head_from(&src);
        // Every head field from src, the tail as it was.
        let mut expect = src;
        expect.stall_hist = numbered_state(50.0).stall_hist;
        expect.sensed_prev = numbered_state(50.0).sensed_prev;
        assert_eq!(dst, expect);

        let mut a = Command::zeroed();
        (a.version, a.uav, a.tick, a.incarnation, a.kind) = (4, 7, 99, 2, 1);
        (a.v_c, a.psi_c, a.h_c, a.u) = (20.0, 0.5, 100.0, [1.0, 2.0, 3.0]);
        (a.recv_stamp_ns, a.send_stamp_ns, a.activated, a.overridden) = (10, 20, 1, 9);
        (a.state, a.force) = (src, [4.0, 5.0, 6.0]);
        let mut b = Command::zeroed();
        b.state = numbered_state(50.0);
        b.copy_from(&a, true);
        assert_eq!(b, a);
        let mut h = Command::zeroed();
        h.state = numbered_state(50.0);
        h.copy_from(&a, false);
        assert_eq!(Command { state: expect, ..a }, h);
    }

    /// The layout is a contract with agents in other languages (docs/wire.md): pin it.
    #[test]
    fn layouts_are_pinned() {
        assert_eq!(size_of::<Body>(), 80);
        assert_eq!(size_of::<ObstacleWire>(), 56);
        assert_eq!(size_of::<OwnParams>(), 72);
        assert_eq!(size_of::<ControllerState>(), 96 + 8 * STALL_SLOTS + 4 * MAX_OBSTACLES);
        assert_eq!(align_of::<View>(), 8);
        assert_eq!(offset_of!(View, own), 48);
        assert_eq!(offset_of!(Command, v_c), 24);
        assert_eq!(offset_of!(Command, state), 96);
        assert_eq!(size_of::<OlfatiParams>(), 120);
        assert_eq!(size_of::<ControllerParams>(), 552);
        assert_eq!(offset_of!(ControllerParams, olfati), 432);
        assert_eq!(size_of::<View>(), 13392);
        assert_eq!(size_of::<Command>(), 1496);
        assert_eq!(offset_of!(Command, force), 1472);
        assert_eq!(offset_of!(View, params), 200);
        assert_eq!(offset_of!(View, state), 752);
        assert_eq!(offset_of!(View, neighbours), 2128);
        assert_eq!(offset_of!(View, extra_leaders), 4688);
        assert_eq!(offset_of!(View, obstacles), 9808);
        assert_eq!(offset_of!(ControllerState, stall_hist), 96);
        assert_eq!(offset_of!(ControllerState, sensed_prev), 1120);
        assert_eq!(offset_of!(ControllerParams, rules), 416);
    }
}
