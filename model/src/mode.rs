//! The interaction mode switch of docs/model.md §3: egalitarian (E) ↔ hierarchical (H).

/// The triggers of the switch, judged from the UAV's own view.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Triggers {
    /// 1. an obstacle is within R_sense.
    pub obstacle_sensed: bool,
    /// 2. a temporary target is active.
    pub temp_target: bool,
    /// 3. a leader in the view is in H.
    pub leader_in_h: bool,
    /// 4. the leaders' mean velocity heading differs from the own heading by more than θ_turn.
    pub sudden_turn: bool,
    /// 5. [SCALE] informed: the bearing to the current target differs from the heading by more
    ///    than `informed_turn_angle`.
    pub informed_turn: bool,
}

/// Updates the hold timer and returns whether the UAV is in H: H while any of triggers 1, 2, 4,
/// 5 holds and for t_hold after the last of them; trigger 3 holds H only while it lasts (it does
/// not restart the timer).
pub fn mode_switch(tr: Triggers, t: f64, t_hold: f64, t_last_trigger: &mut f64) -> bool {
    let sustained = tr.obstacle_sensed || tr.temp_target || tr.sudden_turn || tr.informed_turn;
    if sustained {
        *t_last_trigger = t;
    }
    sustained || t - *t_last_trigger < t_hold - 1e-9 || tr.leader_in_h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_timer_and_trigger_three() {
        let mut last = -1e9;
        let none = Triggers::default();
        assert!(!mode_switch(none, 0.0, 3.0, &mut last));
        let obs = Triggers { obstacle_sensed: true, ..none };
        assert!(mode_switch(obs, 1.0, 3.0, &mut last));
        assert_eq!(last, 1.0);
        assert!(mode_switch(none, 3.9, 3.0, &mut last));
        assert!(!mode_switch(none, 4.0, 3.0, &mut last), "returns to E after t_hold");
        // Trigger 3 holds H only while it lasts.
        let lead = Triggers { leader_in_h: true, ..none };
        assert!(mode_switch(lead, 10.0, 3.0, &mut last));
        assert_eq!(last, 1.0, "trigger 3 does not restart the hold timer");
        assert!(!mode_switch(none, 10.1, 3.0, &mut last));
        for tr in [
            Triggers { temp_target: true, ..none },
            Triggers { sudden_turn: true, ..none },
            Triggers { informed_turn: true, ..none },
        ] {
            let mut l = -1e9;
            assert!(mode_switch(tr, 20.0, 3.0, &mut l));
            assert_eq!(l, 20.0);
        }
    }
}
