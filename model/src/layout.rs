//! Every payload's layout as data: size, alignment and each field's offset and size, in order,
//! for bindings in other languages to be checked against (the Python package's layout test).
use std::mem::{align_of, size_of};

/// One `#[repr(C)]` payload type.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The Rust type's name.
    pub rust: &'static str,
    /// Its pinned iceoryx2 type name (empty for the parts of a batch, which travel as words).
    pub type_name: &'static str,
    pub size: usize,
    pub align: usize,
    /// `(field, offset, size)`, in declaration order.
    pub fields: Vec<(&'static str, usize, usize)>,
}

/// The size of what `_p` points to (read from its type, nothing is read through it).
fn pointee_size<F>(_p: *const F) -> usize {
    size_of::<F>()
}

macro_rules! layout {
    ($t:path, $name:expr, [$($f:ident),* $(,)?]) => {{
        // Exhaustive: a field added to the type without this list does not compile.
        #[allow(dead_code)]
        fn exhaustive(x: &$t) {
            let $t { $($f: _),* } = x;
        }
        let u = std::mem::MaybeUninit::<$t>::uninit();
        let base = u.as_ptr();
        Layout {
            rust: stringify!($t).rsplit("::").next().unwrap_or_default().trim(),
            type_name: $name,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$((
                stringify!($f),
                std::mem::offset_of!($t, $f),
                // SAFETY: a field's address within an allocation of its type (nothing is read).
                pointee_size(unsafe { std::ptr::addr_of!((*base).$f) }),
            )),*],
        }
    }};
}

/// Every payload type of docs/wire.md.
pub fn payloads() -> Vec<Layout> {
    vec![
        layout!(crate::wire::Body, "columba.Body.v1", [id, rank, flags, _pad, pos, vel, speed, heading]),
        layout!(crate::wire::ObstacleWire, "columba.Obstacle.v1", [id, kind, a, b]),
        layout!(
            crate::wire::OwnParams,
            "columba.OwnParams.v1",
            [v_min, v_max, turn_rate, climb_max, r_sense, target, informed, rank]
        ),
        layout!(
            crate::wire::ControllerParams,
            "columba.ControllerParams.v6",
            [
                mass,
                damping,
                t_c,
                t_h,
                k_f,
                r_desire,
                r_comm,
                k_t,
                target_floor,
                r_lim1,
                r_lim2,
                margin,
                k_o,
                k_c,
                r_safe,
                k_vn_e,
                k_vn_h,
                lambda,
                k_ve,
                v_ref,
                k_he,
                h_ref,
                theta_turn,
                t_hold,
                t_stall,
                stall_progress,
                blocked_penalty,
                dt_ctrl,
                rho_min,
                r_arrive,
                w_h,
                ft_max,
                informed_attraction_scale,
                informed_turn_angle,
                lead_speed_margin,
                obstacle_tangent_gain,
                obstacle_lookahead_radii,
                obstacle_lookahead_range,
                collision_lookahead,
                collision_lookahead_range,
                collision_lookahead_floor,
                target_turn_gain,
                rejoin_horizon,
                rejoin_course_time,
                safety_margin,
                safety_horizon,
                safety_turn,
                safety_separation,
                tau_v,
                tau_psi,
                tau_a,
                tau_b,
                rules,
                variant,
                dynamics,
                stall_ticks,
                olfati
            ]
        ),
        layout!(
            crate::wire::OlfatiParams,
            "columba.OlfatiParams.v1",
            [
                epsilon, h_alpha, h_beta, a, b, d, r, d_beta, r_beta, c1_alpha, c2_alpha, c1_beta, c2_beta, c1_gamma,
                c2_gamma
            ]
        ),
        layout!(
            crate::wire::ControllerState,
            "columba.ControllerState.v3",
            [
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
                stall_hist,
                sensed_prev
            ]
        ),
        layout!(
            crate::wire::View,
            "columba.View.v6",
            [
                version,
                uav,
                tick,
                t,
                send_stamp_ns,
                incarnation,
                n_neighbours,
                n_extra_leaders,
                n_obstacles,
                own,
                own_params,
                params,
                state,
                neighbours,
                extra_leaders,
                obstacles
            ]
        ),
        layout!(
            crate::wire::Command,
            "columba.Command.v4",
            [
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
                state,
                force
            ]
        ),
        layout!(
            crate::batch::ViewBatch,
            "",
            [version, agent, tick, t, send_stamp_ns, incarnation, n_views, bytes, _pad, params]
        ),
        layout!(
            crate::batch::ViewRecord,
            "",
            [uav, n_neighbours, n_extra_leaders, n_obstacles, state_bytes, bytes, own, own_params]
        ),
        layout!(crate::batch::CommandBatch, "", [version, agent, tick, incarnation, n_commands]),
        layout!(
            crate::info::RunInfo,
            "columba.RunInfo.v1",
            [
                version,
                n_uavs,
                n_agents,
                uavs_per_agent,
                dt_ctrl,
                host_pid,
                mode,
                tick_timeout_ms,
                ready_timeout_ms,
                run_id,
                scenario
            ]
        ),
        layout!(
            crate::info::AgentInfo,
            "columba.AgentInfo.v1",
            [
                agent,
                first_uav,
                n_uavs,
                status,
                incarnation,
                expect_incarnation,
                spawned,
                transport,
                verdict_seq,
                verdict,
                verdict_uav,
                verdict_incarnation,
                verdict_reason,
                verdict_text,
                rejected,
                reject_tick,
                reject_uav,
                reject_has_limit,
                reject_value,
                reject_limit,
                reject_reason,
                reject_field
            ]
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_is_inside_its_type_and_after_the_one_before() {
        let all = payloads();
        assert_eq!(all.len(), 13);
        for l in &all {
            let mut end = 0;
            for &(f, off, size) in &l.fields {
                assert!(off >= end && off + size <= l.size, "{}.{f} at {off}+{size}", l.rust);
                end = off + size;
            }
            assert_eq!(l.size % l.align, 0, "{}", l.rust);
        }
        let cmd = all.iter().find(|l| l.rust == "Command").expect("Command");
        assert_eq!(cmd.type_name, "columba.Command.v4");
        assert_eq!(cmd.fields.iter().find(|f| f.0 == "state").map(|f| (f.1, f.2)), Some((96, 1376)));
    }
}
