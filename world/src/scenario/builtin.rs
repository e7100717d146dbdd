//! The scenarios of `scenarios/`, compiled into the binary so that `--scenario NAME` works
//! anywhere. `paper` is the default.
pub const BUILTIN: &[(&str, &str)] = &[
    ("paper", include_str!("../../../scenarios/paper.toml")),
    ("trap", include_str!("../../../scenarios/trap.toml")),
    ("swarm30", include_str!("../../../scenarios/swarm30.toml")),
    ("forest", include_str!("../../../scenarios/forest.toml")),
    ("forest-b", include_str!("../../../scenarios/forest-b.toml")),
    ("forest-c", include_str!("../../../scenarios/forest-c.toml")),
    ("forest-d", include_str!("../../../scenarios/forest-d.toml")),
    ("forest-e", include_str!("../../../scenarios/forest-e.toml")),
    ("narrow-gap", include_str!("../../../scenarios/narrow-gap.toml")),
    ("swarm-200", include_str!("../../../scenarios/swarm-200.toml")),
    ("boxes", include_str!("../../../scenarios/boxes.toml")),
    ("swarm-10k", include_str!("../../../scenarios/swarm-10k.toml")),
];

/// The text of a built-in scenario.
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}
