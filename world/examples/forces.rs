//! Which force dominated: runs a scenario with the pigeon controller, tick by tick exactly as
//! `columba sim` does (`tick::Ticker`, one thread), and writes every chosen UAV's force terms
//! (docs/model.md §2) at every control tick in [T0, T1] as CSV on stdout.
//!
//!     cargo run --release -p columba-world --example forces -- SCENARIO SEED UAVS [T0 T1]
//!
//! UAVS: comma-separated ids, or `all`. Columns: the term's x, y (f_ve also z) and the UAV's
//! state, mode, leader count and temporary target.
use columba_model::controller::force_terms;
use columba_world::tick::Ticker;
use columba_world::{Variant, World};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        eprintln!("usage: forces SCENARIO SEED UAVS [T0 T1]");
        std::process::exit(2);
    }
    let scn = columba_world::scenario::load(&args[1]).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2)
    });
    let seed: u64 = args[2].parse().expect("seed");
    let t0: f64 = args.get(4).map_or(0.0, |s| s.parse().expect("t0"));
    let t1: f64 = args.get(5).map_or(f64::INFINITY, |s| s.parse().expect("t1"));
    let mut world = World::new(&scn, seed, Variant::Pigeon).expect("world");
    let uavs: Vec<usize> = if args[3] == "all" {
        (0..world.n_uavs()).collect()
    } else {
        args[3].split(',').map(|s| s.parse().expect("uav id")).collect()
    };
    let mut ticker = Ticker::new(&world, 1);
    println!(
        "t,uav,x,y,speed,heading,mode_h,n_leaders,temp,temp_x,temp_y,ff_x,ff_y,ft_x,ft_y,fo_x,fo_y,fc_x,fc_y,fvn_x,fvn_y,fve_x,fve_y,sum_x,sum_y,psi_c,v_c"
    );
    while world.outcome().is_none() {
        let t = world.time();
        if !(t >= t0 - 1e-9 && t <= t1 + 1e-9) {
            ticker.tick(&mut world);
            continue;
        }
        ticker.tick_observed(&mut world, &|i, view, c| {
            if uavs.contains(&i) {
                let mut st = view.state;
                let tr = force_terms(&view.parts(), &mut st);
                let s = &view.own;
                println!(
                    "{t:.1},{i},{:.1},{:.1},{:.2},{:.1},{},{},{},{:.0},{:.0},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.1},{:.1}",
                    s.pos[0],
                    s.pos[1],
                    s.speed,
                    s.heading.to_degrees(),
                    tr.use_h as u8,
                    tr.n_leaders,
                    st.temp_active,
                    st.temp_target[0],
                    st.temp_target[1],
                    tr.f_f.x,
                    tr.f_f.y,
                    tr.f_t.x,
                    tr.f_t.y,
                    tr.f_o.x,
                    tr.f_o.y,
                    tr.f_c.x,
                    tr.f_c.y,
                    tr.f_vn.x,
                    tr.f_vn.y,
                    tr.f_ve.x,
                    tr.f_ve.y,
                    tr.force.x,
                    tr.force.y,
                    c.psi_c.to_degrees(),
                    c.v_c,
                );
            }
        });
    }
}
