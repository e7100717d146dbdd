//! Scenario parsing and validation under hostile input: random bytes and text, mutated built-in
//! files (never a panic, always a one-line error or a scenario that validates again), one unit test
//! per validation rule naming the exact field, and the built-in layouts against docs/model.md §8.
use super::{BUILTIN, Scenario, ScenarioError, Toggle, builtin, generate_starts, parse_str, validate::validate};
use proptest::prelude::*;
use proptest::sample::Index;

fn paper() -> Scenario {
    parse_str(builtin("paper").unwrap(), "paper.toml").unwrap()
}

fn load_builtin(name: &str) -> Scenario {
    parse_str(builtin(name).unwrap(), name).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Writes `s` as TOML and parses it back: the result of loading that file.
fn reparse(s: &Scenario) -> Result<Scenario, ScenarioError> {
    let text = toml::to_string(s).expect("a scenario serialises to TOML");
    parse_str(&text, "t.toml")
}

/// The field named by the error that loading `s` gives (it must be an `Invalid`).
fn field_of(s: &Scenario) -> String {
    match reparse(s) {
        Err(ScenarioError::Invalid { field, message, .. }) => {
            assert!(!message.is_empty() && !message.contains('\n'), "{field}: {message:?}");
            field
        }
        Err(e) => panic!("expected an invalid field, got: {e}"),
        Ok(_) => panic!("expected an invalid field, the scenario was accepted"),
    }
}

/// Applies `f` to `paper` and returns the field its error names.
fn refused(f: impl FnOnce(&mut Scenario)) -> String {
    let mut s = paper();
    f(&mut s);
    field_of(&s)
}

/// Applies `f` to `paper` and asserts that it still loads.
fn accepted(f: impl FnOnce(&mut Scenario)) {
    let mut s = paper();
    f(&mut s);
    if let Err(e) = reparse(&s) {
        panic!("expected the scenario to be accepted: {e}");
    }
}

/// A property of every result of `parse_str`: no panic (the caller runs it), and either a scenario
/// that validates again and survives a round trip through TOML, or a one-line, non-empty error.
fn check_outcome(r: Result<Scenario, ScenarioError>) -> Result<(), TestCaseError> {
    match r {
        Ok(s) => {
            prop_assert_eq!(validate(&s), Ok(()));
            let again = reparse(&s);
            prop_assert!(again.as_ref() == Ok(&s), "round trip changed the scenario: {:?}", again.err());
        }
        Err(e) => {
            let m = e.to_string();
            prop_assert!(!m.is_empty());
            prop_assert!(!m.contains('\n'), "multi-line error: {:?}", m);
        }
    }
    Ok(())
}

// ---------------------------------------------------------------- random input

/// Pieces of TOML, so that random text gets past the first character now and then.
const TOKENS: &[&str] = &[
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "=",
    ",",
    ".",
    "\"",
    "'",
    "\"\"\"",
    "'''",
    "\n",
    " ",
    "#",
    "\\",
    "\\n",
    "a",
    "k_max",
    "params",
    "types",
    "A",
    "1",
    "-1",
    "0.5",
    "1e308",
    "nan",
    "inf",
    "true",
    "off",
    "1979-05-27",
    "[params]",
    "[types.A]",
    "[[cylinder]]",
    "x = ",
    "\u{1F426}",
    "\r\n",
    "\t",
    "\0",
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_are_refused_without_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let text = String::from_utf8_lossy(&bytes);
        let e = parse_str(&text, "random.toml").expect_err("random bytes are not a scenario");
        let m = e.to_string();
        prop_assert!(!m.is_empty() && !m.contains('\n'), "{:?}", m);
    }

    #[test]
    fn random_printable_text_is_refused_without_panic(text in "[ -~\t\n]{0,1024}") {
        let e = parse_str(&text, "random.toml").expect_err("random text is not a scenario");
        let m = e.to_string();
        prop_assert!(!m.is_empty() && !m.contains('\n'), "{:?}", m);
    }

    #[test]
    fn random_toml_like_text_is_refused_without_panic(
        picks in prop::collection::vec(prop::sample::select(TOKENS), 0..200)
    ) {
        let text = picks.concat();
        let e = parse_str(&text, "random.toml").expect_err("random tokens are not a scenario");
        let m = e.to_string();
        prop_assert!(!m.is_empty() && !m.contains('\n'), "{:?}", m);
    }
}

// ---------------------------------------------------------------- mutated built-ins

/// Values a number in a built-in file is replaced with.
const VALUES: &[&str] = &[
    "nan",
    "NaN",
    "+nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "0.0",
    "-0.0",
    "1",
    "1e308",
    "-1e308",
    "1e400",
    "1e-300",
    "\"x\"",
    "x",
    "\"off\"",
    "true",
    "[]",
    "99999999999999999999",
    "9223372036854775807",
    "-9223372036854775808",
    "4294967295",
    "4294967296",
    "129",
    "33",
    "65",
];

/// Keys inserted as new lines: known ones (duplicates or misplaced) and unknown ones.
const KEYS: &[&str] = &[
    "k_max", "mass", "r_arrive", "loss", "count", "x", "min", "informed", "name", "seed", "foo", "[params]", "[[box]]",
];

#[derive(Debug, Clone)]
enum Mutation {
    DeleteLine(Index),
    DuplicateLine(Index, Index),
    ReplaceNumber(Index, &'static str),
    Truncate(Index),
    InsertKey(Index, &'static str, &'static str),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => any::<Index>().prop_map(Mutation::DeleteLine),
        1 => (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::DuplicateLine(a, b)),
        3 => (any::<Index>(), prop::sample::select(VALUES)).prop_map(|(i, v)| Mutation::ReplaceNumber(i, v)),
        1 => any::<Index>().prop_map(Mutation::Truncate),
        1 => (any::<Index>(), prop::sample::select(KEYS), prop::sample::select(VALUES))
            .prop_map(|(i, k, v)| Mutation::InsertKey(i, k, v)),
    ]
}

/// Byte ranges of the number tokens of `text`: maximal runs of `[0-9.eE+-_]` holding a digit that
/// do not continue a word (so `r_lim1` keeps its 1).
fn number_tokens(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let in_number = |c: u8| c.is_ascii_digit() || b".eE+-_".contains(&c);
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = in_number(b[i]) && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'));
        if !starts {
            i += 1;
            continue;
        }
        let mut j = i;
        while j < b.len() && in_number(b[j]) {
            j += 1;
        }
        if b[i..j].iter().any(u8::is_ascii_digit) {
            out.push((i, j));
        }
        i = j;
    }
    out
}

fn apply(text: &str, m: &Mutation) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let join = |v: Vec<&str>| v.join("\n") + "\n";
    match m {
        Mutation::DeleteLine(i) => {
            let mut v = lines.clone();
            if !v.is_empty() {
                v.remove(i.index(v.len()));
            }
            join(v)
        }
        Mutation::DuplicateLine(i, at) => {
            let mut v = lines.clone();
            if !v.is_empty() {
                let l = v[i.index(v.len())];
                v.insert(at.index(v.len() + 1), l);
            }
            join(v)
        }
        Mutation::ReplaceNumber(i, value) => {
            let toks = number_tokens(text);
            if toks.is_empty() {
                return text.to_string();
            }
            let (a, b) = toks[i.index(toks.len())];
            format!("{}{value}{}", &text[..a], &text[b..])
        }
        Mutation::Truncate(i) => {
            let mut cut = i.index(text.len() + 1);
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            text[..cut].to_string()
        }
        Mutation::InsertKey(i, k, value) => {
            let mut v = lines.clone();
            let line = if k.starts_with('[') { k.to_string() } else { format!("{k} = {value}") };
            v.insert(i.index(v.len() + 1), &line);
            join(v)
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn mutated_builtins_never_panic(
        which in any::<Index>(),
        muts in prop::collection::vec(mutation(), 1..4),
    ) {
        let (name, text) = BUILTIN[which.index(BUILTIN.len())];
        let mut t = text.to_string();
        for m in &muts {
            t = apply(&t, m);
        }
        check_outcome(parse_str(&t, name))?;
    }

    #[test]
    fn each_number_of_paper_replaced_never_panics(at in any::<Index>(), value in prop::sample::select(VALUES)) {
        let t = apply(builtin("paper").unwrap(), &Mutation::ReplaceNumber(at, value));
        check_outcome(parse_str(&t, "paper.toml"))?;
    }
}

#[test]
fn number_tokens_skip_words_and_find_numbers() {
    let t = "r_lim1 = 50.0\nk_t = 1e-5\nx = [-150.0, 0.0]\n";
    let toks: Vec<&str> = number_tokens(t).into_iter().map(|(a, b)| &t[a..b]).collect();
    assert_eq!(toks, ["50.0", "1e-5", "-150.0", "0.0"]);
}

/// Every number written as a float in every built-in: `nan`, `inf` and `-inf` in its place are
/// refused naming that very field (so no float field escapes the finiteness check).
#[test]
fn non_finite_numbers_are_refused_in_every_float_field() {
    for (name, text) in BUILTIN {
        let lines: Vec<&str> = text.lines().collect();
        let mut section = String::new();
        let mut arrays: std::collections::BTreeMap<String, usize> = Default::default();
        let mut checked = 0;
        for (n, line) in lines.iter().enumerate() {
            let l = line.trim();
            if l.starts_with('#') {
                continue;
            }
            if let Some(h) = l.strip_prefix("[[").and_then(|h| h.strip_suffix("]]")) {
                let k = arrays.entry(h.to_string()).and_modify(|k| *k += 1).or_insert(0);
                section = format!("{h}[{k}].");
                continue;
            }
            if let Some(h) = l.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
                section = format!("{h}.");
                continue;
            }
            let Some((k, v)) = l.split_once(" = ") else { continue };
            // The first number of the value, if it is written as a float.
            let Some(&(a, b)) = number_tokens(v).first() else { continue };
            if !v[a..b].contains(['.', 'e']) || v.starts_with('"') || v.starts_with('{') {
                continue;
            }
            let (field, k) = if section.is_empty() { (k.to_string(), k) } else { (format!("{section}{k}"), k) };
            for bad in ["nan", "inf", "-inf"] {
                let mut v2 = lines.clone();
                let new = format!("{k} = {}{bad}{}", &v[..a], &v[b..]);
                v2[n] = &new;
                let t = v2.join("\n");
                match parse_str(&t, name) {
                    Err(ScenarioError::Invalid { field: f, .. }) => assert_eq!(f, field, "{name}: {new}"),
                    other => panic!("{name}: `{new}` gave {other:?}"),
                }
            }
            checked += 1;
        }
        assert!(checked >= 60, "{name}: only {checked} float fields found");
    }
}

// ---------------------------------------------------------------- one test per rule

#[test]
fn rule_non_finite_target() {
    assert_eq!(refused(|s| s.mission.target[1] = f64::NAN), "mission.target");
    assert_eq!(refused(|s| s.mission.target[2] = f64::INFINITY), "mission.target");
}

#[test]
fn rule_non_finite_toggle() {
    assert_eq!(refused(|s| s.rules.ft_max = Toggle::On(f64::NAN)), "rules.ft_max");
    assert_eq!(refused(|s| s.rules.collision_lookahead = Toggle::On(f64::NEG_INFINITY)), "rules.collision_lookahead");
}

#[test]
fn rule_non_finite_is_named_before_relations() {
    // A NaN v_min must say "not finite", not "v_min > v_max".
    let mut s = paper();
    s.types.get_mut("A").unwrap().v_min = f64::NAN;
    match reparse(&s) {
        Err(ScenarioError::Invalid { field, message, .. }) => {
            assert_eq!(field, "types.A.v_min");
            assert!(message.contains("finite"), "{message}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn rule_positive_physical_parameters() {
    assert_eq!(refused(|s| s.params.mass = 0.0), "params.mass");
    assert_eq!(refused(|s| s.params.damping = -0.5), "params.damping");
    assert_eq!(refused(|s| s.params.t_c = 0.0), "params.t_c");
    assert_eq!(refused(|s| s.params.t_h = -2.0), "params.t_h");
    assert_eq!(refused(|s| s.params.v_ref = 0.0), "params.v_ref");
    assert_eq!(refused(|s| s.params.h_ref = 0.0), "params.h_ref");
    assert_eq!(refused(|s| s.params.w_h = 0.0), "params.w_h");
}

#[test]
fn rule_positive_ranges_and_radii() {
    assert_eq!(refused(|s| s.params.r_comm = 0.0), "params.r_comm");
    assert_eq!(refused(|s| s.params.r_desire = -40.0), "params.r_desire");
    assert_eq!(refused(|s| s.params.r_safe = 0.0), "params.r_safe");
    assert_eq!(refused(|s| s.params.r_lim1 = 0.0), "params.r_lim1");
    assert_eq!(refused(|s| s.params.r_lim2 = -1.0), "params.r_lim2");
    assert_eq!(refused(|s| s.params.rho_min = 0.0), "params.rho_min");
    assert_eq!(refused(|s| s.params.r_collision = 0.0), "params.r_collision");
    assert_eq!(refused(|s| s.mission.r_arrive = 0.0), "mission.r_arrive");
    assert_eq!(refused(|s| s.rules.obstacle_lookahead_range = 0.0), "rules.obstacle_lookahead_range");
    assert_eq!(refused(|s| s.rules.collision_lookahead_floor = 0.0), "rules.collision_lookahead_floor");
    assert_eq!(refused(|s| s.rules.safety_margin = Toggle::On(-1.0)), "rules.safety_margin");
    assert_eq!(refused(|s| s.rules.safety_horizon = 0.0), "rules.safety_horizon");
    assert_eq!(refused(|s| s.rules.safety_turn_deg = 0.0), "rules.safety_turn_deg");
    assert_eq!(refused(|s| s.rules.safety_turn_deg = 361.0), "rules.safety_turn_deg");
    assert_eq!(refused(|s| s.rules.safety_separation = -1.0), "rules.safety_separation");
    assert_eq!(refused(|s| s.rules.safety_separation = f64::NAN), "rules.safety_separation");
    accepted(|s| s.rules.safety_separation = 0.0);
    accepted(|s| s.rules.safety_margin = Toggle::On(0.0));
}

#[test]
fn rule_positive_times() {
    assert_eq!(refused(|s| s.params.dt_sim = 0.0), "params.dt_sim");
    assert_eq!(refused(|s| s.params.dt_ctrl = -0.1), "params.dt_ctrl");
    assert_eq!(refused(|s| s.params.tau_v = 0.0), "params.tau_v");
    assert_eq!(refused(|s| s.params.tau_psi = 0.0), "params.tau_psi");
    assert_eq!(refused(|s| s.params.tau_a = -1.0), "params.tau_a");
    assert_eq!(refused(|s| s.params.tau_b = 0.0), "params.tau_b");
    assert_eq!(refused(|s| s.params.t_stall = 0.0), "params.t_stall");
    assert_eq!(refused(|s| s.mission.t_max = 0.0), "mission.t_max");
    assert_eq!(refused(|s| s.mission.t_max = 1e300), "mission.t_max", "a run that cannot end");
    assert_eq!(refused(|s| s.params.t_hold = -1.0), "params.t_hold");
    accepted(|s| s.params.t_hold = 0.0);
}

#[test]
fn rule_gains_are_non_negative() {
    assert_eq!(refused(|s| s.params.k_f = -0.1), "params.k_f");
    assert_eq!(refused(|s| s.params.k_t = -1e-5), "params.k_t");
    assert_eq!(refused(|s| s.params.k_o = -1.0), "params.k_o");
    assert_eq!(refused(|s| s.params.k_c = -1.0), "params.k_c");
    assert_eq!(refused(|s| s.params.k_vn_e = -0.3), "params.k_vn_e");
    assert_eq!(refused(|s| s.params.k_vn_h = -1.0), "params.k_vn_h");
    assert_eq!(refused(|s| s.params.lambda = -0.3), "params.lambda");
    assert_eq!(refused(|s| s.params.k_ve = -0.5), "params.k_ve");
    assert_eq!(refused(|s| s.params.k_he = -0.2), "params.k_he");
    assert_eq!(refused(|s| s.params.target_floor = -1.0), "params.target_floor");
    accepted(|s| {
        s.params.k_f = 0.0;
        s.params.k_o = 0.0;
        s.params.target_floor = 0.0;
    });
}

#[test]
fn rule_toggle_values() {
    assert_eq!(refused(|s| s.rules.ft_max = Toggle::On(0.0)), "rules.ft_max");
    assert_eq!(refused(|s| s.rules.informed_attraction_scale = Toggle::On(-0.2)), "rules.informed_attraction_scale");
    assert_eq!(refused(|s| s.rules.lead_speed_margin = Toggle::On(-2.0)), "rules.lead_speed_margin");
    assert_eq!(refused(|s| s.rules.obstacle_tangent_gain = Toggle::On(-2.0)), "rules.obstacle_tangent_gain");
    assert_eq!(refused(|s| s.rules.obstacle_lookahead_radii = Toggle::On(-1.0)), "rules.obstacle_lookahead_radii");
    assert_eq!(refused(|s| s.rules.collision_lookahead = Toggle::On(-0.5)), "rules.collision_lookahead");
    accepted(|s| s.to_spec_rules());
}

#[test]
fn rule_angles_in_degrees() {
    assert_eq!(refused(|s| s.params.theta_turn_deg = 181.0), "params.theta_turn_deg");
    assert_eq!(refused(|s| s.params.theta_turn_deg = -30.0), "params.theta_turn_deg");
    assert_eq!(refused(|s| s.rules.informed_turn_angle_deg = Toggle::On(200.0)), "rules.informed_turn_angle_deg");
    accepted(|s| s.params.theta_turn_deg = 180.0);
}

#[test]
fn rule_type_values_positive() {
    assert_eq!(refused(|s| s.types.get_mut("A").unwrap().v_min = 0.0), "types.A.v_min");
    assert_eq!(refused(|s| s.types.get_mut("B").unwrap().v_max = -1.0), "types.B.v_max");
    assert_eq!(refused(|s| s.types.get_mut("B").unwrap().turn_rate_deg = 0.0), "types.B.turn_rate_deg");
    assert_eq!(refused(|s| s.types.get_mut("C").unwrap().climb_max = 0.0), "types.C.climb_max");
    assert_eq!(refused(|s| s.types.get_mut("C").unwrap().r_sense = -120.0), "types.C.r_sense");
}

#[test]
fn rule_v_min_above_v_max() {
    assert_eq!(refused(|s| s.types.get_mut("C").unwrap().v_min = 23.0), "types.C.v_min");
    accepted(|s| s.types.get_mut("C").unwrap().v_min = 22.0);
}

#[test]
fn rule_ranges_ordered() {
    assert_eq!(refused(|s| s.start.x = [0.0, -150.0]), "start.x");
    assert_eq!(refused(|s| s.start.y = [120.0, -120.0]), "start.y");
    assert_eq!(refused(|s| s.start.z = [120.0, 80.0]), "start.z");
    assert_eq!(refused(|s| s.start.speed = [18.0, 14.0]), "start.speed");
    assert_eq!(refused(|s| s.start.heading = [0.4, -0.4]), "start.heading");
    assert_eq!(refused(|s| s.start.speed = [-1.0, 14.0]), "start.speed");
    assert_eq!(refused(|s| s.start.heading[0] = f64::NAN), "start.heading");
    accepted(|s| s.start.z = [100.0, 100.0]);
}

#[test]
fn rule_dt_ctrl_multiple_of_dt_sim() {
    assert_eq!(refused(|s| s.params.dt_ctrl = 0.105), "params.dt_ctrl");
    assert_eq!(refused(|s| s.params.dt_ctrl = 0.005), "params.dt_ctrl");
    // 0.3 / 0.01 = 29.999999999999996 in binary: a multiple within the tolerance.
    accepted(|s| s.params.dt_ctrl = 0.3);
    accepted(|s| {
        s.params.dt_ctrl = 0.01;
        s.params.t_stall = 1.0;
    });
    accepted(|s| {
        s.params.dt_sim = 0.001;
        s.params.dt_ctrl = 0.1;
    });
}

#[test]
fn rule_r_safe_below_r_desire() {
    assert_eq!(refused(|s| s.params.r_safe = 40.0), "params.r_safe");
}

#[test]
fn rule_k_max_wire_capacity() {
    assert_eq!(refused(|s| s.params.k_max = 0), "params.k_max");
    assert_eq!(refused(|s| s.params.k_max = 33), "params.k_max");
    accepted(|s| s.params.k_max = 32);
    accepted(|s| s.params.k_max = 1);
}

#[test]
fn rule_max_leaders_wire_capacity() {
    assert_eq!(refused(|s| s.rules.max_leaders = 0), "rules.max_leaders");
    assert_eq!(refused(|s| s.rules.max_leaders = 65), "rules.max_leaders");
    accepted(|s| s.rules.max_leaders = 1);
}

#[test]
fn rule_stall_window_wire_capacity() {
    assert_eq!(refused(|s| s.params.t_stall = 12.9), "params.t_stall"); // 129 ticks
    assert_eq!(refused(|s| s.params.t_stall = 0.04), "params.t_stall"); // 0 ticks
    accepted(|s| s.params.t_stall = 12.8);
    accepted(|s| s.params.t_stall = 0.06);
}

#[test]
fn rule_informed_ids() {
    assert_eq!(refused(|s| s.swarm.informed = vec![0, 10]), "swarm.informed");
    assert_eq!(refused(|s| s.swarm.informed = vec![1, 0, 1]), "swarm.informed");
    assert_eq!(refused(|s| s.swarm.informed.clear()), "swarm.informed");
    accepted(|s| s.swarm.informed = vec![9]);
}

#[test]
fn rule_group_types() {
    assert_eq!(refused(|s| s.swarm.groups[1].types = vec!["B".into(), "Z".into()]), "swarm.groups[1].types");
    assert_eq!(refused(|s| s.swarm.groups[0].types.clear()), "swarm.groups[0].types");
}

#[test]
fn rule_group_count() {
    assert_eq!(refused(|s| s.swarm.groups[2].count = 0), "swarm.groups[2].count");
    // A single group of 0 names the group's count, not "no UAV".
    assert_eq!(
        refused(|s| {
            s.swarm.groups.truncate(1);
            s.swarm.groups[0].count = 0;
        }),
        "swarm.groups[0].count"
    );
    assert_eq!(refused(|s| s.swarm.groups.clear()), "swarm.groups");
}

#[test]
fn rule_start_box_room() {
    assert_eq!(refused(|s| s.start.min_spacing = -1.0), "start.min_spacing");
    assert_eq!(
        refused(|s| {
            s.start.x = [-10.0, 0.0];
            s.start.y = [-10.0, 10.0];
        }),
        "start"
    );
    assert_eq!(refused(|s| s.start.min_spacing = 1e308), "start");
    assert_eq!(refused(|s| s.swarm.groups[2].count = 200), "start");
    accepted(|s| s.start.min_spacing = 0.0);
    accepted(|s| {
        s.swarm.groups.truncate(1);
        s.swarm.groups[0].count = 1;
        s.swarm.informed = vec![0];
        s.start.x = [0.0, 0.0];
        s.start.y = [0.0, 0.0];
        s.start.z = [100.0, 100.0];
    });
}

#[test]
fn rule_comm_loss_probability() {
    assert_eq!(refused(|s| s.comm.loss = 1.5), "comm.loss");
    assert_eq!(refused(|s| s.comm.loss = -0.1), "comm.loss");
    assert_eq!(refused(|s| s.comm.loss = f64::NAN), "comm.loss");
    accepted(|s| s.comm.loss = 1.0);
}

#[test]
fn rule_comm_delay_within_run() {
    assert_eq!(refused(|s| s.comm.delay_ticks = 3001), "comm.delay_ticks");
    accepted(|s| s.comm.delay_ticks = 3000);
}

#[test]
fn rule_cylinder_values() {
    assert_eq!(refused(|s| s.cylinders[0].radius = -60.0), "cylinder[0].radius");
    assert_eq!(refused(|s| s.cylinders[1].radius = 0.0), "cylinder[1].radius");
    assert_eq!(refused(|s| s.cylinders[2].height = 0.0), "cylinder[2].height");
    assert_eq!(refused(|s| s.cylinders[3].x = f64::INFINITY), "cylinder[3].x");
    assert_eq!(refused(|s| s.cylinders[4].y = f64::NAN), "cylinder[4].y");
}

fn with_box(min: [f64; 3], max: [f64; 3]) -> impl FnOnce(&mut Scenario) {
    move |s: &mut Scenario| s.boxes.push(super::BoxObstacle { min, max })
}

fn with_cylinder(x: f64, y: f64, radius: f64) -> impl FnOnce(&mut Scenario) {
    move |s: &mut Scenario| s.cylinders.push(super::Cylinder { x, y, radius, height: 300.0 })
}

#[test]
fn rule_box_min_below_max() {
    assert_eq!(refused(with_box([500.0, 0.0, 0.0], [400.0, 50.0, 300.0])), "box[0].min");
    assert_eq!(refused(with_box([400.0, 0.0, 0.0], [500.0, 50.0, 0.0])), "box[0].min");
    assert_eq!(refused(with_box([400.0, f64::NAN, 0.0], [500.0, 50.0, 300.0])), "box[0].min");
    assert_eq!(refused(with_box([400.0, 0.0, 0.0], [500.0, 50.0, f64::INFINITY])), "box[0].max");
    accepted(with_box([400.0, 0.0, 0.0], [500.0, 50.0, 300.0]));
}

#[test]
fn rule_obstacle_clear_of_start_box() {
    // paper's start box: x in [-150, 0], y in [-120, 120].
    assert_eq!(refused(with_cylinder(10.0, 0.0, 20.0)), "cylinder[5]");
    assert_eq!(refused(with_cylinder(-75.0, 140.0, 25.0)), "cylinder[5]");
    assert_eq!(refused(with_cylinder(-75.0, 0.0, 5.0)), "cylinder[5]");
    // Near the corner (0, 120), 30 m away diagonally but 28 m radius: clear.
    let d = 30.0 / 2.0_f64.sqrt();
    accepted(with_cylinder(d, 120.0 + d, 28.0));
    assert_eq!(refused(with_cylinder(d, 120.0 + d, 31.0)), "cylinder[5]");
    assert_eq!(refused(with_box([-50.0, 100.0, 0.0], [50.0, 200.0, 50.0])), "box[0]");
    accepted(with_box([1.0, 100.0, 0.0], [50.0, 200.0, 300.0]));
}

#[test]
fn rule_obstacle_clear_of_target() {
    // Target (2000, 0, 100), r_lim1 = 50 m.
    assert_eq!(refused(with_cylinder(2000.0, 0.0, 10.0)), "cylinder[5]");
    assert_eq!(refused(with_cylinder(2000.0, 80.0, 40.0)), "cylinder[5]"); // 40 m from its surface
    accepted(with_cylinder(2000.0, 100.0, 40.0)); // 60 m
    assert_eq!(refused(with_box([1900.0, -50.0, 0.0], [2100.0, 50.0, 300.0])), "box[0]");
    assert_eq!(refused(with_box([2030.0, -50.0, 0.0], [2100.0, 50.0, 300.0])), "box[0]"); // 30 m
    // A low building under the target: 100 m below it.
    accepted(with_box([1900.0, -50.0, 0.0], [2100.0, 50.0, 0.5]));
}

#[test]
fn error_messages_stay_on_one_line_with_odd_type_names() {
    let mut s = paper();
    let mut t = s.types["C"].clone();
    t.v_min = 30.0;
    s.types.insert("C\nD".into(), t);
    s.swarm.groups[2].types = vec!["C\nD".into()];
    let e = reparse(&s).unwrap_err();
    assert!(matches!(&e, ScenarioError::Invalid { field, .. } if field == "types.\"C\\nD\".v_min"), "{e:?}");
    assert!(!e.to_string().contains('\n'), "{e}");

    let mut s = paper();
    s.swarm.groups[2].types = vec!["Z\r\n[x]".into()];
    let e = reparse(&s).unwrap_err();
    assert!(matches!(&e, ScenarioError::Invalid { field, .. } if field == "swarm.groups[2].types"), "{e:?}");
    assert!(!e.to_string().contains('\n'), "{e}");
}

// ---------------------------------------------------------------- the built-ins

fn horizontal_gap(a: &super::Cylinder, b: &super::Cylinder) -> f64 {
    (a.x - b.x).hypot(a.y - b.y) - a.radius - b.radius
}

fn rect_gap(x: f64, y: f64, rx: [f64; 2], ry: [f64; 2]) -> f64 {
    let dx = (rx[0] - x).max(x - rx[1]).max(0.0);
    let dy = (ry[0] - y).max(y - ry[1]).max(0.0);
    dx.hypot(dy)
}

/// The ids, informed set and types of docs/model.md §8: `n_inf` type A informed, then B, C, B, ...
fn assert_swarm(name: &str, s: &Scenario, n: usize, n_inf: usize) {
    assert_eq!(s.n_uavs(), n, "{name}");
    assert_eq!(s.swarm.informed, (0..n_inf as u32).collect::<Vec<_>>(), "{name}");
    let types = s.uav_types();
    for (i, t) in types.iter().enumerate() {
        let want = if i < n_inf {
            "A"
        } else if (i - n_inf).is_multiple_of(2) {
            "B"
        } else {
            "C"
        };
        assert_eq!(*t, want, "{name}: type of id {i}");
    }
}

#[test]
fn builtins_are_complete_and_share_the_model_parameters() {
    let p = paper();
    let paper_text = builtin("paper").unwrap();
    assert_eq!(BUILTIN.len(), 12);
    for (name, text) in BUILTIN {
        let s = load_builtin(name);
        assert_eq!(s.name, *name);
        assert!(text.starts_with("# "), "{name}: header comment");
        assert!(!s.description.is_empty() && text.contains("\n[comm]\n"), "{name}");
        assert_eq!((&s.params, &s.rules, &s.types, &s.comm), (&p.params, &p.rules, &p.types, &p.comm), "{name}");
        assert_eq!((s.seed, s.dynamics, s.mission.target), (p.seed, p.dynamics, p.mission.target), "{name}");
        // The back of swarm-10k's start box is 8.3 km from the target.
        assert_eq!(s.mission.t_max, if *name == "swarm-10k" { 900.0 } else { 300.0 }, "{name}");
        assert_eq!((s.start.min_spacing, s.start.speed, s.start.heading), (50.0, [14.0, 18.0], [-0.4, 0.4]));
        // Every key of paper.toml up to its obstacles is written out.
        let head = paper_text.lines().take_while(|l| !l.starts_with("[["));
        for line in head.filter(|l| !l.starts_with('#') && !l.starts_with('[')) {
            if let Some((k, _)) = line.split_once(" = ") {
                assert!(text.lines().any(|l| l.starts_with(&format!("{k} = "))), "{name}: no `{k}`");
            }
        }
    }
}

#[test]
fn every_builtin_places_its_starts() {
    for (name, _) in BUILTIN {
        let s = load_builtin(name);
        for seed in 1..=3 {
            let st = generate_starts(&s, seed).unwrap_or_else(|e| panic!("{name} seed {seed}: {e}"));
            assert_eq!(st.len(), s.n_uavs());
        }
    }
}

#[test]
fn paper_swarm_scenarios_follow_model_md() {
    for name in ["paper", "trap", "narrow-gap"] {
        let s = load_builtin(name);
        assert_eq!(s.n_uavs(), 10);
        assert_eq!(s.swarm.informed, [0, 1]);
        assert_eq!(s.uav_types(), ["A", "A", "B", "B", "B", "B", "C", "C", "C", "C"], "{name}");
        assert_eq!((s.start.x, s.start.y, s.start.z), ([-150.0, 0.0], [-120.0, 120.0], [80.0, 120.0]));
        assert_eq!(s.mission.r_arrive, 150.0);
    }
    let t = load_builtin("trap");
    assert_eq!(t.cylinders.len(), 21);
    assert!(t.cylinders.iter().all(|c| c.radius == 20.0 && c.height == 300.0));
    for end in [(600.0, 250.0), (600.0, -250.0), (900.0, 0.0)] {
        assert!(t.cylinders.iter().any(|c| (c.x, c.y) == end), "{end:?}");
    }
    // Each row, from its end to the apex: touching (centres at most 2 r apart), no gap.
    for sign in [1.0, -1.0] {
        let mut row: Vec<_> = t.cylinders.iter().filter(|c| c.y * sign >= 0.0).collect();
        row.sort_by(|a, b| a.x.total_cmp(&b.x));
        assert_eq!(row.len(), 11);
        for w in row.windows(2) {
            assert!(horizontal_gap(w[0], w[1]) <= 0.0, "{:?} {:?}", w[0], w[1]);
            // On the line from (600, 250 sign) to (900, 0): 250 (x - 600) / 300 + |y| = 250.
            assert!((250.0 * (w[1].x - 600.0) / 300.0 + w[1].y.abs() - 250.0).abs() < 1e-9);
        }
    }
    let g = load_builtin("narrow-gap");
    assert_eq!(g.cylinders.len(), 2);
    let (a, b) = (&g.cylinders[0], &g.cylinders[1]);
    assert!((horizontal_gap(a, b) - 70.0).abs() < 1e-9);
    assert_eq!((a.x, b.x, a.y + b.y), (700.0, 700.0, 0.0), "symmetric about the direct line y = 0");
}

#[test]
fn swarm_scenarios_follow_model_md() {
    let p = paper();
    let s = load_builtin("swarm30");
    assert_swarm("swarm30", &s, 30, 3);
    assert_eq!((s.start.x, s.start.y, s.start.z), ([-300.0, 0.0], [-200.0, 200.0], [80.0, 120.0]));
    assert_eq!(s.cylinders, p.cylinders);
    for name in ["forest", "forest-b", "forest-c", "forest-d", "forest-e"] {
        let s = load_builtin(name);
        assert_swarm(name, &s, 50, 4);
        assert_eq!((s.start.x, s.start.y, s.start.z), ([-300.0, 0.0], [-250.0, 250.0], [80.0, 120.0]));
        assert_eq!(s.mission.r_arrive, 150.0);
        assert_forest(name, &s, 30, 400.0);
    }
    let s = load_builtin("swarm-200");
    assert_swarm("swarm-200", &s, 200, 10);
    assert_eq!((s.start.x, s.start.y, s.start.z), ([-800.0, 0.0], [-600.0, 600.0], [80.0, 120.0]));
    assert_eq!(s.mission.r_arrive, 400.0);
    assert_forest("swarm-200", &s, 40, 600.0);
}

/// The forest generator's constraints (docs/model.md §8), `|y| <= y_max`.
fn assert_forest(name: &str, s: &Scenario, n: usize, y_max: f64) {
    let c = &s.cylinders;
    assert_eq!(c.len(), n, "{name}");
    assert!(s.boxes.is_empty());
    for (i, a) in c.iter().enumerate() {
        assert!((15.0..=35.0).contains(&a.radius) && a.height == 300.0, "{name}: {a:?}");
        assert!((400.0..=1600.0).contains(&a.x) && a.y.abs() <= y_max, "{name}: {a:?}");
        assert!(rect_gap(a.x, a.y, s.start.x, s.start.y) - a.radius >= 150.0, "{name}: {a:?}");
        assert!((a.x - 2000.0).hypot(a.y) - a.radius >= 150.0, "{name}: {a:?}");
        for b in &c[..i] {
            assert!(horizontal_gap(a, b) >= 60.0 - 1e-9, "{name}: {a:?} {b:?}");
        }
    }
}

#[test]
fn boxes_scenario_is_a_street_grid() {
    let s = load_builtin("boxes");
    assert_swarm("boxes", &s, 30, 3);
    assert_eq!((s.start.x, s.start.y, s.start.z), ([-300.0, 0.0], [-200.0, 200.0], [80.0, 120.0]));
    assert!(s.cylinders.is_empty());
    let b = &s.boxes;
    assert!(b.len() >= 4);
    for (i, a) in b.iter().enumerate() {
        assert_eq!((a.min[2], a.max[2]), (0.0, 300.0));
        assert!(a.min[0] >= 400.0 && a.max[0] <= 1600.0 && a.min[1] >= -400.0 && a.max[1] <= 400.0, "{a:?}");
        let far = (0..2).map(|k| (a.min[k] - [2000.0, 0.0][k]).max([2000.0, 0.0][k] - a.max[k]).max(0.0));
        assert!(far.fold(0.0_f64, f64::hypot) >= 150.0, "{a:?}");
        for c in &b[..i] {
            // Streets: two boxes are apart by at least 100 m along x or along y.
            let gx = (a.min[0] - c.max[0]).max(c.min[0] - a.max[0]);
            let gy = (a.min[1] - c.max[1]).max(c.min[1] - a.max[1]);
            assert!(gx >= 100.0 || gy >= 100.0, "{a:?} {c:?}");
        }
    }
    assert!(b.iter().any(|a| a.min[1] < 0.0 && a.max[1] > 0.0), "a block stands on the direct line");
}
