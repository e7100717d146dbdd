//! Scenario files: every model parameter of docs/model.md §7, the swarm, the start box, obstacles,
//! the mission and the communication model. No model constant lives in code: the built-in
//! scenarios are the files of `scenarios/`, compiled in.
mod builtin;
pub mod generate;
mod load;
mod starts;
mod validate;

#[cfg(test)]
mod fuzz_tests;

pub use builtin::{BUILTIN, builtin};
pub use load::{ScenarioError, load, parse_str};
pub use starts::{StartState, generate_starts};

use serde::{Deserialize, Serialize};

/// A scenario as read from its TOML file (after validation, see [`load`]).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// The seed used when the command line gives none.
    pub seed: u64,
    pub dynamics: Dynamics,
    pub mission: Mission,
    pub swarm: Swarm,
    pub start: StartBox,
    pub params: Params,
    pub rules: ScaleRules,
    /// The parameters of the Olfati-Saber (2006) baseline controller (`--controller olfati-saber`).
    pub olfati_saber: OlfatiSaber,
    pub types: std::collections::BTreeMap<String, UavType>,
    #[serde(default)]
    pub comm: Comm,
    /// What a UAV does when its agent is lost.
    #[serde(default)]
    pub faults: FaultSettings,
    #[serde(default, rename = "cylinder")]
    pub cylinders: Vec<Cylinder>,
    #[serde(default, rename = "box")]
    pub boxes: Vec<BoxObstacle>,
    /// UAVs whose start is given, not drawn (`[[uav]]`).
    #[serde(default, rename = "uav", skip_serializing_if = "Vec::is_empty")]
    pub pinned: Vec<PinnedUav>,
}

/// A UAV's start state given in the scenario (`[[uav]] id = 3, pos = [x, y, z], speed = 16.0,
/// heading = 0.0`): the draw of the others keeps min_spacing from it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PinnedUav {
    pub id: u32,
    pub pos: [f64; 3],
    /// m/s.
    pub speed: f64,
    /// rad.
    pub heading: f64,
}

/// A group's own start box: its UAVs' positions are drawn in it instead of `[start]` (speeds and
/// headings still from `[start]`'s ranges).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroupStart {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub z: [f64; 2],
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Dynamics {
    /// The fixed-wing UAV with velocity, heading and altitude hold (docs/model.md §5).
    FixedWing,
    /// The point-mass model of Eq. 1, the agent's force u as the command.
    PointMass,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    /// Target T (m, ENU).
    pub target: [f64; 3],
    /// Arrival: every UAV within this 3-D distance of T.
    pub r_arrive: f64,
    /// Give up after this many simulated seconds.
    pub t_max: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Swarm {
    /// UAV ids are assigned in order over the groups; within a group the types cycle.
    pub groups: Vec<Group>,
    /// Ids of the informed UAVs (those that know the target).
    pub informed: Vec<u32>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Group {
    pub count: u32,
    /// Type names, cycled over the group's ids (`["B", "C"]` gives B, C, B, …).
    pub types: Vec<String>,
    /// The group's own start box (default: `[start]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<GroupStart>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StartBox {
    pub x: [f64; 2],
    pub y: [f64; 2],
    pub z: [f64; 2],
    /// Minimum 3-D distance between two start positions (docs/model.md §8: 2·R_safe).
    pub min_spacing: f64,
    /// Start speed range (m/s).
    pub speed: [f64; 2],
    /// Start heading range (rad).
    pub heading: [f64; 2],
}

/// The model parameters of docs/model.md §7.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// m (kg).
    pub mass: f64,
    /// k: velocity damping (1/s).
    pub damping: f64,
    /// T_c: command horizon (s).
    pub t_c: f64,
    /// T_h: altitude command horizon (s).
    pub t_h: f64,
    pub k_f: f64,
    pub r_desire: f64,
    pub r_comm: f64,
    pub k_max: u32,
    pub k_t: f64,
    /// [SPEC] |e| is replaced by max(|e|, target_floor) in f_t; 0 = the seed's exact form.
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
    pub theta_turn_deg: f64,
    pub t_hold: f64,
    pub t_stall: f64,
    /// Stalled: the distance to T decreased by less than this over t_stall (docs/model.md §4: 10 m).
    pub stall_progress: f64,
    /// Penalty added to a temporary-target candidate whose approach segment is blocked.
    pub blocked_penalty: f64,
    pub tau_v: f64,
    pub tau_psi: f64,
    pub tau_a: f64,
    pub tau_b: f64,
    pub dt_sim: f64,
    pub dt_ctrl: f64,
    pub rho_min: f64,
    pub r_collision: f64,
    /// Pairs closer than r_collision count as collisions only after this time (s).
    pub collision_grace: f64,
    pub w_h: f64,
    /// The values of target_floor and w_H in the plain [SPEC] model (`--rules spec`).
    pub spec_target_floor: f64,
    pub spec_w_h: f64,
}

/// The names [`Scenario::rule_off`] takes, one per [SCALE] rule.
pub const SCALE_RULE_NAMES: &[&str] = &[
    "ft_max",
    "formation_includes_leaders",
    "informed_attraction_scale",
    "leaders_in_range",
    "informed_turn_angle",
    "lead_speed_margin",
    "obstacle_tangent",
    "obstacle_tangent_reference",
    "obstacle_lookahead",
    "collision_lookahead",
    "target_turn",
    "rejoin",
    "obstacle_lookahead_one_side",
    "temp_target_walk",
    "speed_along_heading",
    "safety",
    "safety_dead_end",
    "safety_turn_opening",
    "safety_unknown_slow",
    "safety_graded",
];

/// The names [`Scenario::rule_on`] takes: rules that are off unless a scenario turns them on.
pub const OPTIONAL_RULE_NAMES: &[&str] = &["safety"];

/// The clearance `safety` keeps when `--with safety` turns it on (m).
pub const DEFAULT_SAFETY_MARGIN: f64 = 5.0;

/// A [SCALE] rule's number, or `"off"`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Toggle {
    Off,
    On(f64),
}

impl Toggle {
    pub fn value(self) -> Option<f64> {
        match self {
            Toggle::Off => None,
            Toggle::On(v) => Some(v),
        }
    }
}

impl Serialize for Toggle {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Toggle::Off => s.serialize_str("off"),
            Toggle::On(v) => s.serialize_f64(*v),
        }
    }
}

impl<'de> Deserialize<'de> for Toggle {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Toggle;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or \"off\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Toggle, E> {
                Ok(Toggle::On(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Toggle, E> {
                Ok(Toggle::On(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Toggle, E> {
                Ok(Toggle::On(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Toggle, E> {
                if v == "off" { Ok(Toggle::Off) } else { Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)) }
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum TangentReference {
    /// Own velocity plus the mean velocity of the view's neighbours.
    Flow,
    /// Own heading.
    Heading,
}

/// The [SCALE] rules of docs/model.md §§2–3, 6, each behind its named parameter.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScaleRules {
    pub ft_max: Toggle,
    pub formation_includes_leaders: bool,
    pub informed_attraction_scale: Toggle,
    pub leaders_in_range: bool,
    pub max_leaders: u32,
    pub informed_turn_angle_deg: Toggle,
    pub lead_speed_margin: Toggle,
    pub obstacle_tangent_gain: Toggle,
    pub obstacle_tangent_reference: TangentReference,
    pub obstacle_lookahead_radii: Toggle,
    pub obstacle_lookahead_range: f64,
    pub collision_lookahead: Toggle,
    /// Horizontal range of the collision look-ahead (docs/model.md §2: 100 m).
    pub collision_lookahead_range: f64,
    /// Lower clamp of the predicted closest-approach distance (docs/model.md §2: 1 m).
    pub collision_lookahead_floor: f64,
    /// docs/scale.md: an informed UAV's pull toward its target from behind is turned sideways
    /// (gain κ_t), since a fixed-wing UAV cannot brake below V_min.
    pub target_turn_gain: Toggle,
    /// docs/scale.md: an uninformed UAV with no leader in view steers (as an informed UAV steers to
    /// its target) to where its leaders were last seen, moved on at their last velocity for at
    /// most this many seconds.
    pub rejoin_horizon: Toggle,
    /// The time constant (s) of the leaders' course the rejoin guess moves along: their mean
    /// velocity averaged so that detours round single obstacles do not count.
    pub rejoin_course_time: f64,
    /// docs/scale.md: when the look-ahead path meets obstacles on both sides of the heading (an
    /// oblique row of touching cylinders, a corner), their look-ahead terms all push to one side,
    /// the side the Eq. 8 sum already points to, instead of each from its own axis.
    pub obstacle_lookahead_one_side: bool,
    /// docs/scale.md: a chosen temporary target whose segment from the UAV is blocked is moved
    /// to a side point of the obstacle that blocks it, until the segment is clear (a walk along a
    /// trap's wall to its end); such a target is released once passed, not once behind.
    pub temp_target_walk: bool,
    /// docs/scale.md: the speed command is the desired velocity's component along the heading
    /// (docs/model.md §6 step 5 takes its magnitude), so a hard turn slows the UAV and tightens it.
    pub speed_along_heading: bool,
    /// docs/scale.md: a fixed-wing command is kept only while it leaves the UAV a way out (a
    /// straight part, then a turn within its limits) that keeps this clearance (m) from every
    /// sensed obstacle; otherwise the escape replaces it. Absent: off.
    #[serde(default = "default_safety_margin")]
    pub safety_margin: Toggle,
    /// The longest straight part of a way out (s). Absent: 8.
    #[serde(default = "default_safety_horizon")]
    pub safety_horizon: f64,
    /// The turn a way out must fly clear (degrees, up to 360: a full circle). Absent: 180.
    #[serde(default = "default_safety_turn_deg")]
    pub safety_turn_deg: f64,
    /// The separation (m) the rule keeps between two UAVs: a neighbour whose closest approach
    /// (both flown on for 5 s) comes within half of it is resolved vertically to all of it; 0: no
    /// vertical resolution. Absent: 10.
    #[serde(default = "default_safety_separation")]
    pub safety_separation: f64,
    /// docs/scale.md: with `safety` on, a way out must also keep clear of a wall across a corridor
    /// that is closed on both sides as far as the UAV senses (it may end unseen). Absent: true.
    #[serde(default = "default_true")]
    pub safety_dead_end: bool,
    /// docs/scale.md: with `safety` on, a way out's turn is checked past `safety_turn_deg` for as
    /// long as it still closes on an obstacle within reach of its circle (up to a full circle).
    /// Absent: true.
    #[serde(default = "default_true")]
    pub safety_turn_opening: bool,
    /// docs/scale.md: with `safety` on, a command whose way out is free only through space the
    /// UAV does not sense (farther than R_sense − margin) is slowed to V_min. Absent: true.
    #[serde(default = "default_true")]
    pub safety_unknown_slow: bool,
    /// docs/scale.md: with `safety` on, where no way out keeps the margin, the escape flies the
    /// earliest that keeps half of it, else one that keeps outside every footprint. Absent: true.
    #[serde(default = "default_true")]
    pub safety_graded: bool,
}

fn default_true() -> bool {
    true
}

fn default_safety_margin() -> Toggle {
    Toggle::Off
}

fn default_safety_horizon() -> f64 {
    8.0
}

fn default_safety_turn_deg() -> f64 {
    180.0
}

fn default_safety_separation() -> f64 {
    12.0
}

/// The Olfati-Saber (2006) flocking baseline, algorithm 3 (src/model/olfati.rs). Lengths in m.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OlfatiSaber {
    /// ε of the σ-norm (the paper: 0.1).
    pub epsilon: f64,
    /// h of the bump function for α-agents (0.2) and for β-agents (0.9).
    pub h_alpha: f64,
    pub h_beta: f64,
    /// a, b of the uneven sigmoid of φ_α, 0 < a ≤ b (5, 5).
    pub a: f64,
    pub b: f64,
    /// Desired distance d and interaction range r of α-agents (the paper: r = 1.2 d).
    pub d: f64,
    pub r: f64,
    /// Desired distance d' and range r' of β-agents (obstacles).
    pub d_beta: f64,
    pub r_beta: f64,
    /// Gains of the gradient (c1) and velocity (c2) terms for α-, β- and γ-agents.
    pub c1_alpha: f64,
    pub c2_alpha: f64,
    pub c1_beta: f64,
    pub c2_beta: f64,
    pub c1_gamma: f64,
    pub c2_gamma: f64,
}

/// A UAV type (docs/model.md §7).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct UavType {
    pub v_min: f64,
    pub v_max: f64,
    /// ψ̇_max in degrees per second.
    pub turn_rate_deg: f64,
    /// ż_max (m/s).
    pub climb_max: f64,
    pub r_sense: f64,
}

/// What a UAV does when its agent is lost (`[faults]`).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FaultSettings {
    #[serde(default)]
    pub loss_policy: LossPolicy,
}

/// The loss policy of docs/model.md's runtime: `hold` the last command, `loiter` (circle in place at
/// V_min and the current altitude), or `land` (V_min, straight on, descend to the ground and stop).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum LossPolicy {
    #[default]
    Hold,
    Loiter,
    Land,
}

/// The communication model between the world and each view.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Comm {
    /// Each neighbour is seen as it was this many control ticks ago.
    #[serde(default)]
    pub delay_ticks: u32,
    /// Probability that a neighbour link drops out of a view at a tick (seeded).
    #[serde(default)]
    pub loss: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Cylinder {
    pub x: f64,
    pub y: f64,
    pub radius: f64,
    pub height: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoxObstacle {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Scenario {
    /// The group of every UAV, by id.
    pub fn group_of_uavs(&self) -> Vec<usize> {
        self.swarm.groups.iter().enumerate().flat_map(|(k, g)| std::iter::repeat_n(k, g.count as usize)).collect()
    }

    /// The group of UAV `id` (none past the swarm), without a table of every UAV.
    pub fn group_of(&self, id: usize) -> Option<usize> {
        let mut end = 0usize;
        for (k, g) in self.swarm.groups.iter().enumerate() {
            end = end.saturating_add(g.count as usize);
            if id < end {
                return Some(k);
            }
        }
        None
    }

    /// The type name of UAV `id` (none past the swarm).
    pub fn type_of(&self, id: usize) -> Option<&str> {
        let k = self.group_of(id)?;
        let first: usize = self.swarm.groups[..k].iter().map(|g| g.count as usize).sum();
        let g = &self.swarm.groups[k];
        g.types.get((id - first) % g.types.len().max(1)).map(String::as_str)
    }

    /// The box UAV positions of group `k` are drawn in (its own, else `[start]`'s).
    pub fn start_box_of_group(&self, k: usize) -> ([f64; 2], [f64; 2], [f64; 2]) {
        match &self.swarm.groups[k].start {
            Some(g) => (g.x, g.y, g.z),
            None => (self.start.x, self.start.y, self.start.z),
        }
    }

    pub fn n_uavs(&self) -> usize {
        self.swarm.groups.iter().map(|g| g.count as usize).sum()
    }

    /// The type name of every UAV, by id.
    pub fn uav_types(&self) -> Vec<&str> {
        let mut out = Vec::with_capacity(self.n_uavs());
        for g in &self.swarm.groups {
            for k in 0..g.count as usize {
                out.push(g.types[k % g.types.len()].as_str());
            }
        }
        out
    }

    /// Sets every [SCALE] rule off: the plain [SPEC] model of docs/model.md §7.
    pub fn to_spec_rules(&mut self) {
        let r = &mut self.rules;
        r.ft_max = Toggle::Off;
        r.formation_includes_leaders = false;
        r.informed_attraction_scale = Toggle::Off;
        r.leaders_in_range = false;
        r.informed_turn_angle_deg = Toggle::Off;
        r.lead_speed_margin = Toggle::Off;
        r.obstacle_tangent_gain = Toggle::Off;
        r.obstacle_tangent_reference = TangentReference::Heading;
        r.obstacle_lookahead_radii = Toggle::Off;
        r.collision_lookahead = Toggle::Off;
        r.target_turn_gain = Toggle::Off;
        r.rejoin_horizon = Toggle::Off;
        r.obstacle_lookahead_one_side = false;
        r.temp_target_walk = false;
        r.speed_along_heading = false;
        r.safety_margin = Toggle::Off;
        r.safety_dead_end = false;
        r.safety_turn_opening = false;
        r.safety_unknown_slow = false;
        r.safety_graded = false;
        self.params.target_floor = self.params.spec_target_floor;
        self.params.w_h = self.params.spec_w_h;
    }

    /// Turns one [SCALE] rule off by name (`columba compare --without NAME`, for ablations); the
    /// names are [`SCALE_RULE_NAMES`]. `obstacle_tangent_reference` off means `heading`.
    pub fn rule_off(&mut self, name: &str) -> Result<(), String> {
        let r = &mut self.rules;
        match name {
            "ft_max" => r.ft_max = Toggle::Off,
            "formation_includes_leaders" => r.formation_includes_leaders = false,
            "informed_attraction_scale" => r.informed_attraction_scale = Toggle::Off,
            "leaders_in_range" => r.leaders_in_range = false,
            "informed_turn_angle" => r.informed_turn_angle_deg = Toggle::Off,
            "lead_speed_margin" => r.lead_speed_margin = Toggle::Off,
            "obstacle_tangent" => r.obstacle_tangent_gain = Toggle::Off,
            "obstacle_tangent_reference" => r.obstacle_tangent_reference = TangentReference::Heading,
            "obstacle_lookahead" => r.obstacle_lookahead_radii = Toggle::Off,
            "collision_lookahead" => r.collision_lookahead = Toggle::Off,
            "target_turn" => r.target_turn_gain = Toggle::Off,
            "rejoin" => r.rejoin_horizon = Toggle::Off,
            "obstacle_lookahead_one_side" => r.obstacle_lookahead_one_side = false,
            "temp_target_walk" => r.temp_target_walk = false,
            "speed_along_heading" => r.speed_along_heading = false,
            "safety" => r.safety_margin = Toggle::Off,
            "safety_dead_end" => r.safety_dead_end = false,
            "safety_turn_opening" => r.safety_turn_opening = false,
            "safety_unknown_slow" => r.safety_unknown_slow = false,
            "safety_graded" => r.safety_graded = false,
            _ => return Err(format!("unknown rule `{name}` (one of {})", SCALE_RULE_NAMES.join(", "))),
        }
        Ok(())
    }

    /// Turns a rule that is off by default on with its default value (`columba compare --with
    /// NAME`); the names are [`OPTIONAL_RULE_NAMES`]. A rule already on keeps its value.
    pub fn rule_on(&mut self, name: &str) -> Result<(), String> {
        match name {
            "safety" => {
                if self.rules.safety_margin == Toggle::Off {
                    self.rules.safety_margin = Toggle::On(DEFAULT_SAFETY_MARGIN);
                }
            }
            _ => return Err(format!("unknown rule `{name}` (one of {})", OPTIONAL_RULE_NAMES.join(", "))),
        }
        Ok(())
    }

    /// Resizes the swarm to `n` UAVs by changing the count of the last group.
    pub fn set_n_uavs(&mut self, n: usize) -> Result<(), ScenarioError> {
        let others: usize = self.n_uavs() - self.swarm.groups.last().map_or(0, |g| g.count as usize);
        if n < others.max(1) {
            return Err(ScenarioError::invalid(
                &self.name,
                "swarm.groups",
                format!("-n {n} is smaller than the {others} UAVs of the groups before the last"),
            ));
        }
        if let Some(g) = self.swarm.groups.last_mut() {
            g.count = (n - others) as u32;
        }
        validate::validate(self).map_err(|(field, msg)| ScenarioError::invalid(&self.name, &field, msg))
    }
}
