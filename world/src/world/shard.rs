//! A tick's neighbourhoods prepared and its views written on several threads at once.
//!
//! [`World::prepare_uav`] writes only its own UAV's lists (its Verlet candidates, neighbours, extra
//! leaders and sensed obstacles) and, in its thread's scratch, what the dynamics checks need of
//! it; it reads what [`World::prepare_snapshot`] froze for the tick.
//! [`World::split`] hands those two parts out as borrows: one [`Frozen`] that every thread reads,
//! and one [`Lists`] per range of UAVs that only its thread writes. A sharded host prepares and
//! publishes each core's UAVs on that core's thread with them; [`World::prepare_uav`] and
//! [`World::fill_view`] are the same code over the whole swarm, so a UAV's lists and view do not
//! depend on how the swarm was split (tested below).
use super::*;
use std::ops::Range;

/// Scratch of one preparing thread: the candidates of the UAV at hand, a rank bitmap, and what
/// the dynamics checks need of the UAVs it prepared this tick.
#[derive(Debug)]
pub struct Scratch {
    cands: Vec<Cand>,
    rank_bits: RankSet,
    pub(super) checks: Checks,
}

impl Scratch {
    pub(super) fn new(n: usize) -> Scratch {
        Scratch { cands: Vec::new(), rank_bits: RankSet::new(n), checks: Checks::new() }
    }
}

/// What [`World::step`] checks, gathered from the prepared lists while they are at hand (each
/// thread its own UAVs'): the pairs of neighbours and the (UAV, obstacle) pairs within reach of a
/// collision or a penetration in the coming control period, and the least separation² and
/// clearance at the tick. Order-free: the step sorts and merges them.
#[derive(Debug)]
pub(super) struct Checks {
    pub(super) pairs: Vec<(u32, u32)>,
    pub(super) obs: Vec<(u32, u32)>,
    pub(super) min_sep2: f64,
    pub(super) min_clearance: f64,
}

impl Checks {
    fn new() -> Checks {
        Checks { pairs: Vec::new(), obs: Vec::new(), min_sep2: f64::INFINITY, min_clearance: f64::INFINITY }
    }

    pub(super) fn clear(&mut self) {
        self.pairs.clear();
        self.obs.clear();
        self.min_sep2 = f64::INFINITY;
        self.min_clearance = f64::INFINITY;
    }

    /// UAV `i`'s checks from its neighbours `nbr` and sensed obstacles `sensed` (as listed).
    fn add(&mut self, f: &Frozen, i: usize, nbr: &[u32], sensed: &[(f64, u32)]) {
        let reach = f.scenario.params.r_collision + CHECK_REACH;
        // Square roots only where needed: min √ = √ min (√ is monotone), and |d|² ≥ fl(reach²)
        // implies |d| ≥ reach (√fl(x²) = x).
        let reach2 = if reach > 1e-150 { reach * reach } else { f64::INFINITY };
        let xi = Vec3::from(f.current[i].pos);
        for &e in nbr {
            let j = (e & !(1 << 31)) as usize;
            let d2 = (Vec3::from(f.current[j].pos) - xi).norm_squared();
            self.min_sep2 = self.min_sep2.min(d2);
            if d2 < reach2 && d2.sqrt() < reach {
                self.pairs.push((i.min(j) as u32, i.max(j) as u32));
            }
        }
        for &(rho, o) in sensed {
            self.min_clearance = self.min_clearance.min(rho);
            let ob = &f.obstacles[o as usize];
            if ob.footprint_distance(Vec2::new(xi.x, xi.y)) < CHECK_REACH / 2.0 && xi.z < ob.top() + CHECK_REACH / 2.0 {
                self.obs.push((i as u32, o));
            }
        }
    }
}

/// What a tick's neighbourhood search and views read (frozen between
/// [`World::prepare_snapshot`] and [`World::step`]).
pub struct Frozen<'a> {
    scenario: &'a Scenario,
    params: &'a ControllerParams,
    seed: u64,
    tick: u64,
    /// The candidate lists were built from nothing (not in last tick's order).
    fresh: bool,
    current: &'a [Body],
    /// The bodies as seen this tick (after the communication delay).
    seen: &'a [Body],
    seen_xy: &'a [[f64; 2]],
    key_of: &'a [u32],
    own: &'a [OwnParams],
    ctrl: &'a [ControllerState],
    informed: &'a [bool],
    obstacles: &'a [Obstacle],
    obstacle_wire: &'a [ObstacleWire],
    obstacle_cells: &'a ObstacleCells,
    id_of_rank: &'a [u32],
    /// Per UAV, the start of its candidate list (len n + 1).
    cand_start: &'a [u32],
}

impl Frozen<'_> {
    /// UAV `i` as it is at this tick.
    pub fn body(&self, i: usize) -> &Body {
        &self.current[i]
    }

    /// Whether UAV `i` is informed.
    pub fn is_informed(&self, i: usize) -> bool {
        self.informed[i]
    }

    /// Whether UAV `i` is lost at this tick (its controller does not run).
    pub fn is_lost(&self, i: usize) -> bool {
        self.current[i].flags & FLAG_LOST != 0
    }
}

/// The lists of the UAVs of one range, for one thread to prepare and read.
pub struct Lists<'a> {
    range: Range<usize>,
    /// `cand_ids[0]` is candidate slot `cand_base` of the whole swarm.
    cand_base: usize,
    cand_ids: &'a mut [u32],
    nbr: &'a mut [u32],
    n_nbr: &'a mut [u8],
    extra: &'a mut [u32],
    n_extra: &'a mut [u8],
    sensed: &'a mut [(f64, u32)],
    n_sensed: &'a mut [u8],
    scratch: &'a mut Scratch,
}

/// One UAV's prepared lists, as a view is filled from them.
struct Nbhd<'a> {
    nbr: &'a [u32],
    extra: &'a [u32],
    sensed: &'a [(f64, u32)],
}

/// Borrows what the tick froze (see [`Frozen`]) from `$w`, field by field, so that the lists can
/// be borrowed mutably beside it.
macro_rules! frozen {
    ($w:expr) => {{
        let delay = $w.scenario.comm.delay_ticks as usize;
        Frozen {
            scenario: &$w.scenario,
            params: &$w.params,
            seed: $w.seed,
            tick: $w.tick,
            fresh: $w.candidates.fresh,
            current: &$w.current,
            seen: if delay > 0 { &$w.history[0] } else { &$w.current },
            seen_xy: &$w.seen_xy,
            key_of: &$w.key_of,
            own: &$w.own,
            ctrl: &$w.ctrl,
            informed: &$w.informed,
            obstacles: &$w.obstacles,
            obstacle_wire: &$w.obstacle_wire,
            obstacle_cells: &$w.obstacle_cells,
            id_of_rank: &$w.id_of_rank,
            cand_start: &$w.candidates.start,
        }
    }};
}

/// The first `len` items of `s`, leaving the rest in `s`.
pub(super) fn take<'a, T>(s: &mut &'a mut [T], len: usize) -> &'a mut [T] {
    let (a, b) = std::mem::take(s).split_at_mut(len);
    *s = b;
    a
}

impl World {
    /// The tick's frozen part and the lists of the UAV ranges that `cuts` (increasing UAV
    /// indices in 0..=n) delimit: `[0, cuts[0])`, `[cuts[0], cuts[1])`, …, `[cuts[last], n)`.
    /// Each range's UAVs can then be prepared ([`Lists::prepare_uav`]) and their views filled
    /// ([`Lists::fill_own_view`]) on a thread of its own, after [`World::prepare_snapshot`].
    pub fn split(&mut self, cuts: &[usize]) -> (Frozen<'_>, Vec<Lists<'_>>) {
        assert!(cuts.windows(2).all(|w| w[0] <= w[1]) && cuts.iter().all(|&c| c <= self.n), "bad cuts {cuts:?}");
        while self.scratch.len() < cuts.len() + 1 {
            self.scratch.push(Scratch::new(self.n));
        }
        let f = frozen!(self);
        let mut cand_ids = &mut self.candidates.ids[..];
        let mut nbr = &mut self.nbr[..];
        let mut n_nbr = &mut self.n_nbr[..];
        let mut extra = &mut self.extra[..];
        let mut n_extra = &mut self.n_extra[..];
        let mut sensed = &mut self.sensed[..];
        let mut n_sensed = &mut self.n_sensed[..];
        let mut scratch = self.scratch.iter_mut();
        let mut lists = Vec::with_capacity(cuts.len() + 1);
        let mut lo = 0;
        for &hi in cuts.iter().chain(std::iter::once(&self.n)) {
            let k = hi - lo;
            let c = (f.cand_start[hi] - f.cand_start[lo]) as usize;
            lists.push(Lists {
                range: lo..hi,
                cand_base: f.cand_start[lo] as usize,
                cand_ids: take(&mut cand_ids, c),
                nbr: take(&mut nbr, k * MAX_NEIGHBOURS),
                n_nbr: take(&mut n_nbr, k),
                extra: take(&mut extra, k * MAX_LEADERS),
                n_extra: take(&mut n_extra, k),
                sensed: take(&mut sensed, k * MAX_OBSTACLES),
                n_sensed: take(&mut n_sensed, k),
                scratch: scratch.next().expect("a scratch per range"),
            });
            lo = hi;
        }
        (f, lists)
    }

    /// UAV `i`'s neighbours, leaders and sensed obstacles for this tick (after
    /// [`World::prepare_snapshot`]).
    #[inline]
    pub fn prepare_uav(&mut self, i: usize) {
        let f = frozen!(self);
        let mut lists = Lists {
            range: 0..self.n,
            cand_base: 0,
            cand_ids: &mut self.candidates.ids,
            nbr: &mut self.nbr,
            n_nbr: &mut self.n_nbr,
            extra: &mut self.extra,
            n_extra: &mut self.n_extra,
            sensed: &mut self.sensed,
            n_sensed: &mut self.n_sensed,
            scratch: &mut self.scratch[0],
        };
        lists.prepare_uav(&f, i);
    }

    /// UAV `i`'s view into `v`; of the controller state only the head unless `tail`; the fields
    /// the same for every UAV of the tick only when `whole`.
    pub(super) fn fill_view_with(&self, i: usize, v: &mut View, tail: bool, whole: bool) {
        let f = frozen!(self);
        let nb = Nbhd {
            nbr: &self.nbr[i * MAX_NEIGHBOURS..][..self.n_nbr[i] as usize],
            extra: &self.extra[i * MAX_LEADERS..][..self.n_extra[i] as usize],
            sensed: &self.sensed[i * MAX_OBSTACLES..][..self.n_sensed[i] as usize],
        };
        fill(&f, &nb, i, v, tail, whole);
    }
}

impl Lists<'_> {
    /// The UAVs whose lists these are.
    pub fn range(&self) -> Range<usize> {
        self.range.clone()
    }

    /// [`World::prepare_uav`] for UAV `i` of this range.
    #[inline]
    pub fn prepare_uav(&mut self, f: &Frozen, i: usize) {
        assert!(self.range.contains(&i), "UAV {i} is not in {:?}", self.range);
        let li = i - self.range.start;
        let p = &f.scenario.params;
        let r_comm = p.r_comm;
        let k_max = (p.k_max as usize).min(MAX_NEIGHBOURS);
        let max_leaders = (f.scenario.rules.max_leaders as usize).min(MAX_LEADERS);
        let leaders_in_range = f.scenario.rules.leaders_in_range;
        let loss = f.scenario.comm.loss;
        let r2 = r_comm * r_comm;
        let (seed, tick) = (f.seed, f.tick);
        let me = &f.current[i];
        let (xi, yi) = (me.pos[0], me.pos[1]);
        let my_rank = me.rank;
        // Everyone within R_comm (horizontal, strictly) that this UAV hears, nearest first (d²,
        // then id; d² ≥ +0, so its bits order like the values).
        let list = &mut self.cand_ids
            [f.cand_start[i] as usize - self.cand_base..f.cand_start[i + 1] as usize - self.cand_base];
        let Scratch { cands: sorted, rank_bits, .. } = &mut *self.scratch;
        sorted.resize(list.len(), Cand::default());
        let (seen_xy, key_of) = (f.seen_xy, f.key_of);
        for (c, &j) in sorted.iter_mut().zip(list.iter()) {
            let p = seen_xy[j as usize];
            let (dx, dy) = (p[0] - xi, p[1] - yi);
            *c = Cand::new(dx * dx + dy * dy, j, key_of[j as usize]);
        }
        if f.fresh {
            sorted.sort_unstable();
        } else {
            // In the order of the last tick, so nearly sorted: an insertion sort is a pass.
            insertion_sort(sorted);
        }
        for (slot, c) in list.iter_mut().zip(sorted.iter()) {
            *slot = c.j();
        }
        let mut nc = sorted.partition_point(|c| c.d2() < r2);
        if loss > 0.0 {
            let mut w = 0;
            for k in 0..nc {
                let c = sorted[k];
                if !link_dropped(seed, tick, i as u32, c.j(), loss) {
                    sorted[w] = c;
                    w += 1;
                }
            }
            nc = w;
        }
        let cands = &sorted[..nc];
        let nb = nc.min(k_max);
        // How many leaders (better ranked, not lost) are among those that count.
        let pool = if leaders_in_range { cands } else { &cands[..nb] };
        let n_lead = pool.iter().filter(|c| c.key() < my_rank).count();
        // The leaders kept are the max_leaders best ranked (ranks are distinct).
        let rank_cut = if n_lead > max_leaders {
            // The max_leaders-th best rank among them.
            for c in pool.iter().filter(|c| c.key() < my_rank) {
                rank_bits.insert(c.key());
            }
            rank_bits.take_nth(max_leaders)
        } else {
            u32::MAX
        };
        // Neighbours, flagged when they are leaders; the remaining leaders go to `extra`.
        let base = li * MAX_NEIGHBOURS;
        // (Whether a UAV is a leader is as unpredictable as the ranks: no branches on it.)
        for (k, c) in cands[..nb].iter().enumerate() {
            let key = c.key();
            let is_leader = (key < my_rank) & (key <= rank_cut);
            self.nbr[base + k] = c.j() | (is_leader as u32) << 31;
        }
        self.n_nbr[li] = nb as u8;
        let mut ne = 0usize;
        if leaders_in_range && nb == k_max {
            // At most max_leaders ≤ MAX_LEADERS of them (see rank_cut), in rank order.
            // Every candidate is written at slot ne, which only a leader keeps. (A leader's rank
            // is below its viewer's, at most n, so far below i32::MAX for any swarm that fits in
            // memory: it fits an i32, whose compares SSE2 has.)
            let mut keys = [i32::MAX; MAX_LEADERS + 1];
            let mut ids = [0u32; MAX_LEADERS + 1];
            for c in &cands[nb..] {
                let key = c.key();
                keys[ne] = key as i32;
                ids[ne] = c.j();
                ne += ((key < my_rank) & (key <= rank_cut)) as usize;
            }
            keys[ne] = i32::MAX;
            let ebase = li * MAX_LEADERS;
            let out = &mut self.extra[ebase..ebase + MAX_LEADERS];
            if ne <= SMALL_RANK_SORT {
                place_by_rank(&keys, &ids, ne, out);
            } else {
                for &k in &keys[..ne] {
                    rank_bits.insert(k as u32);
                }
                let mut q = 0;
                rank_bits.drain(|rank| {
                    out[q] = f.id_of_rank[rank as usize];
                    q += 1;
                });
            }
        }
        self.n_extra[li] = ne as u8;
        // Sensed obstacles, nearest first.
        let x = Vec3::from(me.pos);
        let r_sense = f.own[i].r_sense;
        let sensed = &mut self.sensed[li * MAX_OBSTACLES..(li + 1) * MAX_OBSTACLES];
        let mut ns = 0usize;
        for &k in f.obstacle_cells.near([xi, yi]) {
            let rho = f.obstacles[k as usize].surface_distance(x).rho;
            if rho < r_sense {
                if ns < MAX_OBSTACLES {
                    sensed[ns] = (rho, k);
                    ns += 1;
                } else if lt((rho, k), sensed[ns - 1]) {
                    sensed[ns - 1] = (rho, k);
                } else {
                    continue;
                }
                let mut q = ns - 1;
                while q > 0 && lt(sensed[q], sensed[q - 1]) {
                    sensed.swap(q, q - 1);
                    q -= 1;
                }
            }
        }
        self.n_sensed[li] = ns as u8;
        let nbr = &self.nbr[base..base + nb];
        self.scratch.checks.add(f, i, nbr, &sensed[..ns]);
    }

    /// [`World::fill_own_view`] for UAV `i` of this range (after its [`Lists::prepare_uav`]).
    pub fn fill_own_view(&self, f: &Frozen, i: usize, v: &mut View) {
        self.fill_with(f, i, v, f.informed[i], true);
    }

    /// UAV `i`'s view into `v` (after its [`Lists::prepare_uav`]); of the controller state only
    /// the head unless `tail`. With `whole` false, `v` must already hold a view of this tick:
    /// the fields that are the same for every UAV of a tick are left as they are.
    pub fn fill_with(&self, f: &Frozen, i: usize, v: &mut View, tail: bool, whole: bool) {
        assert!(self.range.contains(&i), "UAV {i} is not in {:?}", self.range);
        let li = i - self.range.start;
        let nb = Nbhd {
            nbr: &self.nbr[li * MAX_NEIGHBOURS..][..self.n_nbr[li] as usize],
            extra: &self.extra[li * MAX_LEADERS..][..self.n_extra[li] as usize],
            sensed: &self.sensed[li * MAX_OBSTACLES..][..self.n_sensed[li] as usize],
        };
        fill(f, &nb, i, v, tail, whole);
    }
}

/// Writes UAV `i`'s view of this tick into `v` from its lists (see [`World::fill_view`]); of the
/// controller state only the head unless `tail`; the fields that are the same for every UAV of
/// the tick (version, tick, time, parameters) only when `whole`.
fn fill(f: &Frozen, nb: &Nbhd, i: usize, v: &mut View, tail: bool, whole: bool) {
    if whole {
        v.version = WIRE_VERSION;
        v.tick = f.tick;
        v.t = f.tick as f64 * f.scenario.params.dt_ctrl;
        v.params = *f.params;
    }
    v.uav = i as u32;
    v.own = f.current[i];
    v.own_params = f.own[i];
    v.state.copy_from(&f.ctrl[i], tail);
    for (slot, &e) in v.neighbours.iter_mut().zip(nb.nbr) {
        let mut b = f.seen[(e & !(1 << 31)) as usize];
        if e & (1 << 31) != 0 {
            b.flags |= FLAG_LEADER;
        }
        *slot = b;
    }
    v.n_neighbours = nb.nbr.len() as u32;
    for (slot, &j) in v.extra_leaders.iter_mut().zip(nb.extra) {
        let mut b = f.seen[j as usize];
        b.flags |= FLAG_LEADER;
        *slot = b;
    }
    v.n_extra_leaders = nb.extra.len() as u32;
    for (slot, &(_, k)) in v.obstacles.iter_mut().zip(nb.sensed) {
        *slot = f.obstacle_wire[k as usize];
    }
    v.n_obstacles = nb.sensed.len() as u32;
}

#[cfg(test)]
mod tests {
    use super::*;
    use columba_model::control_own;

    /// Views of a split tick, each range on a thread of its own, against the whole world's.
    fn split_views(w: &mut World, cuts: &[usize]) -> Vec<Box<View>> {
        let n = w.n_uavs();
        let (f, lists) = w.split(cuts);
        let f = &f;
        let mut out: Vec<(usize, Box<View>)> = std::thread::scope(|s| {
            let hs: Vec<_> = lists
                .into_iter()
                .map(|mut l| {
                    s.spawn(move || {
                        let mut views = Vec::new();
                        // Backwards: the order of preparation must not matter.
                        for i in l.range().rev() {
                            l.prepare_uav(f, i);
                            let mut v = View::boxed();
                            l.fill_own_view(f, i, &mut v);
                            views.push((i, v));
                        }
                        views
                    })
                })
                .collect();
            hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
        });
        out.sort_by_key(|(i, _)| *i);
        assert_eq!(out.len(), n);
        out.into_iter().map(|(_, v)| v).collect()
    }

    fn whole_views(w: &mut World) -> Vec<Box<View>> {
        (0..w.n_uavs())
            .map(|i| {
                w.prepare_uav(i);
                let mut v = View::boxed();
                w.fill_own_view(i, &mut v);
                v
            })
            .collect()
    }

    fn as_bytes(v: &View) -> &[u8] {
        // SAFETY: View is a repr(C) plain-data type; reading its bytes is fine.
        unsafe { std::slice::from_raw_parts(v as *const View as *const u8, std::mem::size_of::<View>()) }
    }

    /// Flies two copies of a scenario for `ticks`, one prepared whole and one split at `cuts`
    /// (a different split each tick), and checks every view byte for byte.
    fn check(sc: Scenario, ticks: usize, cuts: &[&[usize]]) {
        let mut a = World::new(&sc, 7, Variant::Pigeon).unwrap();
        let mut b = World::new(&sc, 7, Variant::Pigeon).unwrap();
        for t in 0..ticks {
            a.prepare_snapshot();
            b.prepare_snapshot();
            let va = whole_views(&mut a);
            let vb = split_views(&mut b, cuts[t % cuts.len()]);
            for (i, (x, y)) in va.iter().zip(&vb).enumerate() {
                assert!(as_bytes(x) == as_bytes(y), "tick {t}: UAV {i}'s view differs");
            }
            let mut c = Box::new(Command::zeroed());
            for (i, v) in va.iter().enumerate() {
                control_own(v, &mut c);
                a.apply_command(i, &c);
                b.apply_command(i, &c);
            }
            a.step();
            b.step();
        }
        assert_eq!(a.trajectory_hash(), b.trajectory_hash());
    }

    #[test]
    fn split_preparation_gives_the_same_views_as_the_whole_world() {
        let sc = crate::scenario::load("swarm30").unwrap();
        check(sc, 40, &[&[15], &[0], &[30], &[3, 17, 17, 29], &[10, 20]]);
    }

    #[test]
    fn split_preparation_with_delay_and_loss_gives_the_same_views() {
        let mut sc = crate::scenario::load("swarm30").unwrap();
        sc.comm.delay_ticks = 2;
        sc.comm.loss = 0.2;
        check(sc, 30, &[&[11], &[5, 25]]);
    }
}
