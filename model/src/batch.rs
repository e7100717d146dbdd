//! The per-agent batches every transport carries (docs/wire.md): one view batch from the host to
//! an agent and one command batch back per tick, each a sequence of 8-byte words.
//!
//! A view batch is a [`ViewBatch`] header (what every view of the tick shares: version, tick,
//! time, incarnation, parameters) and `n_views` records, each only as long as what it holds: a
//! [`ViewRecord`] (the UAV, its counts, its own state and parameters), the controller state (its
//! 96-byte head, and its 1,280-byte tail only for an informed UAV, the only kind whose controller
//! uses it), then exactly `n_neighbours` and `n_extra_leaders` bodies and `n_obstacles`
//! obstacles. A command batch is a [`CommandBatch`] header and `n_commands` whole [`Command`]s,
//! read and written in place.
//!
//! Every reader here checks what it is handed (sizes, counts, capacities) and fails with a
//! [`BatchError`]: a batch comes from another process.
use crate::wire::{
    Body, Command, ControllerParams, ControllerState, MAX_LEADERS, MAX_NEIGHBOURS, MAX_OBSTACLES, ObstacleWire, View,
    ViewRef,
};
#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use std::mem::{align_of, offset_of, size_of};

/// A word of a view batch: the payload of an agent's view service is a slice of them (the type
/// name pins the batch layout; an agent of another layout cannot open the service).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.ViewBatch.v2"))]
pub struct ViewWord(pub u64);

/// A word of a command batch (an agent's command service), as [`ViewWord`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend), type_name("columba.CommandBatch.v1"))]
pub struct CommandWord(pub u64);

/// The words of a slice of [`ViewWord`]s or [`CommandWord`]s.
pub fn words<W: Word>(w: &[W]) -> &[u64] {
    // SAFETY: W is a #[repr(C)] struct of one u64 (the trait is sealed to the two above).
    unsafe { std::slice::from_raw_parts(w.as_ptr().cast::<u64>(), w.len()) }
}

/// [`words`], to write.
pub fn words_mut<W: Word>(w: &mut [W]) -> &mut [u64] {
    // SAFETY: as in `words`.
    unsafe { std::slice::from_raw_parts_mut(w.as_mut_ptr().cast::<u64>(), w.len()) }
}

/// [`ViewWord`] and [`CommandWord`].
pub trait Word: sealed::Sealed {}
impl Word for ViewWord {}
impl Word for CommandWord {}
mod sealed {
    pub trait Sealed {}
    impl Sealed for super::ViewWord {}
    impl Sealed for super::CommandWord {}
}

/// Host → agent, once per agent per tick: the header of a view batch.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewBatch {
    /// WIRE_VERSION.
    pub version: u32,
    /// The agent the batch is for.
    pub agent: u32,
    /// Control tick k; [`crate::wire::STOP_TICK`]: the agent exits (then `n_views` is 0).
    pub tick: u64,
    /// Simulated time (s).
    pub t: f64,
    /// Host monotonic clock when the batch was sent (ns since the host's epoch).
    pub send_stamp_ns: u64,
    /// The incarnation the host expects to answer.
    pub incarnation: u32,
    pub n_views: u32,
    /// Length of the batch in bytes, header included (a multiple of 8).
    pub bytes: u32,
    pub _pad: u32,
    pub params: ControllerParams,
}

/// One view of a view batch; the state, bodies and obstacles follow it (see the module).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewRecord {
    pub uav: u32,
    pub n_neighbours: u32,
    pub n_extra_leaders: u32,
    pub n_obstacles: u32,
    /// Bytes of controller state that follow: [`STATE_HEAD`] or the whole state.
    pub state_bytes: u32,
    /// Length of the record in bytes, this header included (a multiple of 8).
    pub bytes: u32,
    pub own: Body,
    pub own_params: crate::wire::OwnParams,
}

/// Agent → host, once per agent per tick: the header of a command batch; `n_commands`
/// [`Command`]s follow.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandBatch {
    /// WIRE_VERSION.
    pub version: u32,
    pub agent: u32,
    /// The tick answered ([`crate::wire::READY_TICK`]: hellos).
    pub tick: u64,
    pub incarnation: u32,
    pub n_commands: u32,
}

/// Bytes of [`ControllerState`]'s head, the part every UAV's view carries.
pub const STATE_HEAD: usize = offset_of!(ControllerState, stall_hist);
const STATE_ALL: usize = size_of::<ControllerState>();
const HEAD: usize = size_of::<ViewBatch>();
const RECORD: usize = size_of::<ViewRecord>();
const BODY: usize = size_of::<Body>();
const OBSTACLE: usize = size_of::<ObstacleWire>();
const CMD_HEAD: usize = size_of::<CommandBatch>();

/// Why a batch was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BatchError {
    /// Shorter than its header or than it says.
    Short { have: usize, need: usize },
    /// A count beyond its capacity, or a record whose length disagrees with its counts.
    Malformed(&'static str),
    /// The writer's buffer cannot hold another record.
    Full,
}

impl std::fmt::Display for BatchError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BatchError::Short { have, need } => write!(f, "batch of {have} bytes, {need} needed"),
            BatchError::Malformed(what) => write!(f, "malformed batch: {what}"),
            BatchError::Full => f.write_str("batch buffer full"),
        }
    }
}

impl std::error::Error for BatchError {}

/// The length of a view record with these counts.
pub const fn view_record_bytes(nn: usize, ne: usize, no: usize, tail: bool) -> usize {
    RECORD + if tail { STATE_ALL } else { STATE_HEAD } + (nn + ne) * BODY + no * OBSTACLE
}

/// The longest view batch of `k` views, in words.
pub const fn view_batch_words(k: usize) -> usize {
    (HEAD + k * view_record_bytes(MAX_NEIGHBOURS, MAX_LEADERS, MAX_OBSTACLES, true)) / 8
}

/// A command batch of `k` commands, in words.
pub const fn command_batch_words(k: usize) -> usize {
    (CMD_HEAD + k * size_of::<Command>()) / 8
}

// Every part starts on a word.
const _: () = assert!(
    HEAD.is_multiple_of(8) && RECORD.is_multiple_of(8) && STATE_HEAD.is_multiple_of(8) && STATE_ALL.is_multiple_of(8)
);
const _: () = assert!(
    BODY.is_multiple_of(8)
        && OBSTACLE.is_multiple_of(8)
        && CMD_HEAD.is_multiple_of(8)
        && size_of::<Command>().is_multiple_of(8)
);

// What a reader borrows in place needs no more than a word's alignment.
const _: () = assert!(
    align_of::<ViewBatch>() <= 8
        && align_of::<ViewRecord>() <= 8
        && align_of::<ControllerState>() <= 8
        && align_of::<Body>() <= 8
        && align_of::<ObstacleWire>() <= 8
);

/// The `n` values of type `T` at byte `at` of `buf`, in place.
///
/// # Safety
/// `T` is a #[repr(C)] wire type of plain numbers (every bit pattern valid) aligned to at most 8;
/// `buf` starts on a word (it is the bytes of a `&[u64]`), `at` is a multiple of 8, and
/// `at + n·size_of::<T>() <= buf.len()`.
unsafe fn in_place<T>(buf: &[u8], at: usize, n: usize) -> &[T] {
    debug_assert!(at.is_multiple_of(8) && (buf.as_ptr() as usize).is_multiple_of(8));
    debug_assert!(at + n * size_of::<T>() <= buf.len());
    // SAFETY: the caller's promise.
    unsafe { std::slice::from_raw_parts(buf.as_ptr().add(at).cast::<T>(), n) }
}

fn bytes_of<T>(v: &T) -> &[u8] {
    // SAFETY: T is a #[repr(C)] wire type of plain numbers with explicit padding.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

fn bytes_of_slice<T>(v: &[T]) -> &[u8] {
    // SAFETY: as in `bytes_of`, for a slice of them.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}

/// Writes `n` bytes from `src` into the value or array at `dst`.
///
/// # Safety
/// `dst` is valid for `n` bytes of a #[repr(C)] value of plain numbers.
unsafe fn copy_into(src: &[u8], dst: *mut u8, n: usize) {
    debug_assert!(src.len() >= n);
    // SAFETY: the caller's promise for `dst`; `src` holds n bytes (checked by every caller).
    unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), dst, n) }
}

/// The bytes of a word buffer.
pub fn as_bytes(words: &[u64]) -> &[u8] {
    bytes_of_slice(words)
}

/// The bytes of a word buffer, to write.
pub fn as_bytes_mut(words: &mut [u64]) -> &mut [u8] {
    // SAFETY: any byte pattern is a valid u64.
    unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), words.len() * 8) }
}

/// Writes one agent's view batch into a word buffer (shared memory or a socket's frame): the
/// header last, each view as a record. It holds where it is, not the buffer: hand it the same
/// buffer every time.
#[derive(Debug, Clone)]
pub struct ViewBatchWriter {
    len: usize,
    head: ViewBatch,
}

impl ViewBatchWriter {
    /// A batch for `agent`; its header fields come from the first view pushed.
    pub fn new(agent: u32) -> ViewBatchWriter {
        let head = ViewBatch { version: crate::wire::WIRE_VERSION, agent, bytes: HEAD as u32, ..ViewBatch::zeroed() };
        ViewBatchWriter { len: HEAD, head }
    }

    /// Views so far.
    pub fn len(&self) -> usize {
        self.head.n_views as usize
    }

    pub fn is_empty(&self) -> bool {
        self.head.n_views == 0
    }

    /// Appends `v` to the batch in `words`; the state tail goes with it only when the UAV is
    /// informed. The fields every view of a batch shares are taken from the first.
    pub fn push(&mut self, words: &mut [u64], v: &View) -> Result<(), BatchError> {
        let buf = as_bytes_mut(words);
        let tail = v.own_params.informed != 0;
        let (nb, el, ob) = (v.neighbours(), v.extra_leaders(), v.obstacles());
        let n = view_record_bytes(nb.len(), el.len(), ob.len(), tail);
        if self.len + n > buf.len() {
            return Err(BatchError::Full);
        }
        if self.head.n_views == 0 {
            self.head.version = v.version;
            self.head.tick = v.tick;
            self.head.t = v.t;
            self.head.incarnation = v.incarnation;
            self.head.params = v.params;
        }
        let r = ViewRecord {
            uav: v.uav,
            n_neighbours: nb.len() as u32,
            n_extra_leaders: el.len() as u32,
            n_obstacles: ob.len() as u32,
            state_bytes: if tail { STATE_ALL } else { STATE_HEAD } as u32,
            bytes: n as u32,
            own: v.own,
            own_params: v.own_params,
        };
        let state = &bytes_of(&v.state)[..r.state_bytes as usize];
        let mut at = self.len;
        for part in [bytes_of(&r), state, bytes_of_slice(nb), bytes_of_slice(el), bytes_of_slice(ob)] {
            buf[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        debug_assert_eq!(at, self.len + n);
        self.len = at;
        self.head.n_views += 1;
        Ok(())
    }

    /// Writes the header into `words` (tick `tick_if_empty` when the batch holds no view, as a
    /// stop does) and returns the batch's length in words.
    pub fn finish(mut self, words: &mut [u64], send_stamp_ns: u64, tick_if_empty: u64) -> usize {
        if self.head.n_views == 0 {
            self.head.tick = tick_if_empty;
        }
        self.head.send_stamp_ns = send_stamp_ns;
        self.head.bytes = self.len as u32;
        let h = self.head;
        as_bytes_mut(words)[..HEAD].copy_from_slice(bytes_of(&h));
        self.len / 8
    }
}

/// Reads a view batch record by record into a [`View`].
pub struct ViewBatchReader<'a> {
    buf: &'a [u8],
    at: usize,
    left: u32,
    head: &'a ViewBatch,
}

/// A record of a view batch, read in place ([`ViewBatchReader::next_ref`]).
#[derive(Debug, Clone, Copy)]
pub struct RecordRef<'a> {
    /// What the controller reads.
    pub view: ViewRef<'a>,
    /// The record's controller state: all of it for an informed UAV, else its head (the tail,
    /// `stall_hist` and `sensed_prev`, is zero the whole run).
    state: &'a [u8],
}

impl RecordRef<'_> {
    /// Writes the record's controller state into `st`: its bytes, and when the record holds
    /// only the head, a zero tail unless `tail_is_zero` says `st`'s already is.
    pub fn state_into(&self, st: &mut ControllerState, tail_is_zero: bool) {
        // SAFETY: `state` is STATE_HEAD or STATE_ALL bytes (checked by `next_ref`), a prefix of
        // a ControllerState, which is plain numbers.
        unsafe { copy_into(self.state, (st as *mut ControllerState).cast(), self.state.len()) };
        if self.state.len() == STATE_HEAD && !tail_is_zero {
            st.stall_hist = [0.0; crate::wire::STALL_SLOTS];
            st.sensed_prev = [0; MAX_OBSTACLES];
        }
    }
}

impl<'a> ViewBatchReader<'a> {
    /// The batch in `words` (its header checked: its length and version are the caller's to judge).
    pub fn new(words: &'a [u64]) -> Result<ViewBatchReader<'a>, BatchError> {
        let buf = as_bytes(words);
        if buf.len() < HEAD {
            return Err(BatchError::Short { have: buf.len(), need: HEAD });
        }
        // SAFETY: HEAD bytes are there, at the start of a word buffer; ViewBatch is plain numbers.
        let head = unsafe { &in_place::<ViewBatch>(buf, 0, 1)[0] };
        let bytes = head.bytes as usize;
        if bytes < HEAD || !bytes.is_multiple_of(8) {
            return Err(BatchError::Malformed("batch length"));
        }
        if bytes > buf.len() {
            return Err(BatchError::Short { have: buf.len(), need: bytes });
        }
        Ok(ViewBatchReader { buf: &buf[..bytes], at: HEAD, left: head.n_views, head })
    }

    pub fn header(&self) -> &'a ViewBatch {
        self.head
    }

    /// Views not yet read.
    pub fn remaining(&self) -> usize {
        self.left as usize
    }

    /// The views not yet read, cut into at most `parts` readers of consecutive views, as even in
    /// count as they go; each part ends where the next begins, so each refuses what
    /// [`ViewBatchReader::next_into`] refuses over the whole. Only the record lengths are read
    /// here.
    pub fn split(&self, parts: usize) -> Result<Vec<ViewBatchReader<'a>>, BatchError> {
        let total = self.left as usize;
        let parts = parts.clamp(1, total.max(1));
        let mut out = Vec::with_capacity(parts);
        let mut at = self.at;
        for p in 0..parts {
            let count = total / parts + usize::from(p < total % parts);
            let start = at;
            for _ in 0..count {
                let rest = &self.buf[at..];
                let n = record_head(rest)?.bytes as usize;
                if n < RECORD || !n.is_multiple_of(8) {
                    return Err(BatchError::Malformed("record length"));
                }
                if rest.len() < n {
                    return Err(BatchError::Short { have: rest.len(), need: n });
                }
                at += n;
            }
            // The last part keeps the batch's end: bytes after its last view are refused there.
            let end = if p + 1 == parts { self.buf.len() } else { at };
            out.push(ViewBatchReader { buf: &self.buf[..end], at: start, left: count as u32, head: self.head });
        }
        Ok(out)
    }

    /// The next view, read in place, or `None` after the last.
    pub fn next_ref(&mut self) -> Result<Option<RecordRef<'a>>, BatchError> {
        if self.left == 0 {
            return if self.at == self.buf.len() {
                Ok(None)
            } else {
                Err(BatchError::Malformed("bytes after the last view"))
            };
        }
        let buf = self.buf;
        let rest = &buf[self.at..];
        let r = record_head(rest)?;
        let (nn, ne, no) = (r.n_neighbours as usize, r.n_extra_leaders as usize, r.n_obstacles as usize);
        if nn > MAX_NEIGHBOURS || ne > MAX_LEADERS || no > MAX_OBSTACLES {
            return Err(BatchError::Malformed("a count beyond its capacity"));
        }
        let sb = r.state_bytes as usize;
        if sb != STATE_HEAD && sb != STATE_ALL {
            return Err(BatchError::Malformed("state length"));
        }
        let n = view_record_bytes(nn, ne, no, sb == STATE_ALL);
        if r.bytes as usize != n {
            return Err(BatchError::Malformed("record length"));
        }
        if rest.len() < n {
            return Err(BatchError::Short { have: rest.len(), need: n });
        }
        let at = self.at;
        let h = self.head;
        // SAFETY: the record's n bytes are in `buf` (checked above), which is the bytes of a word
        // buffer; every part starts on a word (the sizes are multiples of 8, asserted at compile
        // time) and is plain numbers; the counts are within the capacities.
        let record = r;
        let (neighbours, extra_leaders, obstacles) = unsafe {
            let body = at + RECORD + sb;
            (
                in_place::<Body>(buf, body, nn),
                in_place::<Body>(buf, body + nn * BODY, ne),
                in_place::<ObstacleWire>(buf, body + (nn + ne) * BODY, no),
            )
        };
        let view = ViewRef {
            uav: record.uav,
            tick: h.tick,
            t: h.t,
            incarnation: h.incarnation,
            own: &record.own,
            own_params: &record.own_params,
            params: &h.params,
            neighbours,
            extra_leaders,
            obstacles,
        };
        self.at += n;
        self.left -= 1;
        Ok(Some(RecordRef { view, state: &buf[at + RECORD..at + RECORD + sb] }))
    }

    /// The next view into `v` (every field the controller reads), or `None` after the last.
    pub fn next_into(&mut self, v: &mut View) -> Result<Option<()>, BatchError> {
        let Some(r) = self.next_ref()? else { return Ok(None) };
        let (h, rv) = (self.head, r.view);
        v.version = h.version;
        v.tick = h.tick;
        v.t = h.t;
        v.send_stamp_ns = h.send_stamp_ns;
        v.incarnation = h.incarnation;
        v.params = h.params;
        v.uav = rv.uav;
        v.n_neighbours = rv.neighbours.len() as u32;
        v.n_extra_leaders = rv.extra_leaders.len() as u32;
        v.n_obstacles = rv.obstacles.len() as u32;
        v.own = *rv.own;
        v.own_params = *rv.own_params;
        r.state_into(&mut v.state, false);
        v.neighbours[..rv.neighbours.len()].copy_from_slice(rv.neighbours);
        v.extra_leaders[..rv.extra_leaders.len()].copy_from_slice(rv.extra_leaders);
        v.obstacles[..rv.obstacles.len()].copy_from_slice(rv.obstacles);
        Ok(Some(()))
    }
}

/// The record header at the start of `rest`, in place (`rest` starts on a word of a batch).
fn record_head(rest: &[u8]) -> Result<&ViewRecord, BatchError> {
    if rest.len() < RECORD {
        return Err(BatchError::Short { have: rest.len(), need: RECORD });
    }
    // SAFETY: RECORD bytes are there; every record starts on a word of a word buffer (record
    // lengths are multiples of 8, checked by each reader); ViewRecord is plain numbers.
    Ok(unsafe { &in_place::<ViewRecord>(rest, 0, 1)[0] })
}

impl ViewBatch {
    /// All fields zero.
    pub fn zeroed() -> Self {
        // SAFETY: #[repr(C)] of integers and floats only; the all-zero pattern is valid.
        unsafe { std::mem::zeroed() }
    }
}

impl ViewRecord {
    /// All fields zero.
    pub fn zeroed() -> Self {
        // SAFETY: as for ViewBatch.
        unsafe { std::mem::zeroed() }
    }
}

/// The header and the commands of a command batch in `words`, in place; an error when the words
/// cannot hold the header or the commands it counts, or it counts more than `max`.
pub fn commands(words: &[u64], max: usize) -> Result<(&CommandBatch, &[Command]), BatchError> {
    let have = words.len() * 8;
    if have < CMD_HEAD {
        return Err(BatchError::Short { have, need: CMD_HEAD });
    }
    // SAFETY: the words are 8-aligned (CommandBatch's and Command's alignment) and hold the
    // header; both are plain numbers, any bit pattern valid.
    let head: &CommandBatch = unsafe { &*words.as_ptr().cast::<CommandBatch>() };
    let n = head.n_commands as usize;
    if n > max {
        return Err(BatchError::Malformed("more commands than the agent has UAVs"));
    }
    let need = CMD_HEAD + n * size_of::<Command>();
    if have < need {
        return Err(BatchError::Short { have, need });
    }
    // SAFETY: as above; `need` bytes are there.
    let cmds = unsafe { std::slice::from_raw_parts(words.as_ptr().add(CMD_HEAD / 8).cast::<Command>(), n) };
    Ok((head, cmds))
}

/// The header and `n` command slots of a command batch in `words`, to write in place (the slots
/// hold what the buffer held: the caller writes every field it sends).
pub fn commands_mut(words: &mut [u64], n: usize) -> (&mut CommandBatch, &mut [Command]) {
    assert!(words.len() >= command_batch_words(n), "a command batch of {n} needs {} words", command_batch_words(n));
    let p = words.as_mut_ptr();
    // SAFETY: 8-aligned words, long enough (asserted), header and slots disjoint; plain numbers.
    unsafe {
        let head = &mut *p.cast::<CommandBatch>();
        let cmds = std::slice::from_raw_parts_mut(p.add(CMD_HEAD / 8).cast::<Command>(), n);
        head.n_commands = n as u32;
        (head, cmds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{OwnParams, STOP_TICK, WIRE_VERSION};

    fn view(uav: u32, nn: usize, ne: usize, no: usize, informed: bool) -> Box<View> {
        let mut v = View::boxed();
        v.version = WIRE_VERSION;
        v.uav = uav;
        v.tick = 42;
        v.t = 4.2;
        v.incarnation = 3;
        v.params.k_f = 1.5;
        v.own.id = uav;
        v.own.pos = [uav as f64, 2.0, 3.0];
        v.own_params = OwnParams { informed: informed as u32, v_max: 30.0, ..OwnParams::zeroed() };
        v.state = ControllerState::initial();
        v.state.temp_target = [uav as f64, 1.0];
        if informed {
            v.state.stall_hist[5] = 7.0;
            v.state.sensed_prev[1] = 9;
        }
        for k in 0..nn {
            v.neighbours[k].id = 100 + k as u32;
        }
        for k in 0..ne {
            v.extra_leaders[k].id = 200 + k as u32;
        }
        for k in 0..no {
            v.obstacles[k].id = 300 + k as u32;
        }
        (v.n_neighbours, v.n_extra_leaders, v.n_obstacles) = (nn as u32, ne as u32, no as u32);
        v
    }

    /// What a reader rebuilds: the view with the entries past the counts as the reader's buffer
    /// had them, and the send stamp of the batch.
    fn seen(v: &View, stamp: u64) -> Box<View> {
        let mut w = Box::new(*v);
        w.send_stamp_ns = stamp;
        for k in v.n_neighbours as usize..MAX_NEIGHBOURS {
            w.neighbours[k] = Body::zeroed();
        }
        for k in v.n_extra_leaders as usize..MAX_LEADERS {
            w.extra_leaders[k] = Body::zeroed();
        }
        for k in v.n_obstacles as usize..MAX_OBSTACLES {
            w.obstacles[k] = ObstacleWire::zeroed();
        }
        w
    }

    #[test]
    fn a_batch_round_trips_each_view_at_the_length_of_what_it_holds() {
        let views = [view(4, 3, 0, 2, false), view(5, 32, 64, 64, true), view(6, 0, 0, 0, false)];
        let mut words = vec![0u64; view_batch_words(3)];
        let mut w = ViewBatchWriter::new(2);
        for v in &views {
            w.push(&mut words, v).unwrap();
        }
        assert_eq!(w.len(), 3);
        let n = w.finish(&mut words, 77, STOP_TICK);
        let expect = HEAD
            + view_record_bytes(3, 0, 2, false)
            + view_record_bytes(32, 64, 64, true)
            + view_record_bytes(0, 0, 0, false);
        assert_eq!(n * 8, expect);
        assert_eq!(view_record_bytes(3, 0, 2, false), 176 + 96 + 3 * 80 + 2 * 56);
        let mut r = ViewBatchReader::new(&words[..n]).unwrap();
        assert_eq!((r.header().agent, r.header().tick, r.header().n_views), (2, 42, 3));
        for v in &views {
            // A buffer that held an informed UAV's tail before: an uninformed view zeroes it.
            let mut got = view(9, 0, 0, 0, true);
            for k in 0..MAX_NEIGHBOURS {
                got.neighbours[k] = Body::zeroed();
            }
            got.obstacles = [ObstacleWire::zeroed(); MAX_OBSTACLES];
            r.next_into(&mut got).unwrap().unwrap();
            assert_eq!(*got, *seen(v, 77));
        }
        assert_eq!(r.next_into(&mut View::boxed()).unwrap(), None);
    }

    #[test]
    fn a_split_batch_reads_the_same_views_in_parts() {
        let views: Vec<_> = (0..7).map(|k| view(k, k as usize * 3, k as usize % 2, 5, k % 3 == 0)).collect();
        let mut words = vec![0u64; view_batch_words(7)];
        let mut w = ViewBatchWriter::new(1);
        for v in &views {
            w.push(&mut words, v).unwrap();
        }
        let n = w.finish(&mut words, 5, STOP_TICK);
        let r = ViewBatchReader::new(&words[..n]).unwrap();
        for parts in [1, 2, 3, 7, 20] {
            let split = r.split(parts).unwrap();
            assert_eq!(split.len(), parts.min(7));
            let counts: Vec<usize> = split.iter().map(|p| p.remaining()).collect();
            assert_eq!(counts.iter().sum::<usize>(), 7);
            assert!(counts.iter().max().unwrap() - counts.iter().min().unwrap() <= 1, "{counts:?}");
            let mut k = 0;
            for mut p in split {
                loop {
                    let mut got = View::boxed();
                    if p.next_into(&mut got).unwrap().is_none() {
                        break;
                    }
                    assert!(*got == *seen(&views[k], 5), "{parts} parts: view {k}");
                    k += 1;
                }
            }
            assert_eq!(k, 7);
        }
        // Bytes after the last view are refused by the last part, as by the whole.
        let mut longer = words[..n].to_vec();
        longer.push(0);
        let bytes = (n + 1) as u32 * 8;
        as_bytes_mut(&mut longer)[offset_of!(ViewBatch, bytes)..][..4].copy_from_slice(&bytes.to_ne_bytes());
        let parts = ViewBatchReader::new(&longer).unwrap().split(2).unwrap();
        let mut last = parts.into_iter().last().unwrap();
        let mut got = View::boxed();
        while let Ok(Some(())) = last.next_into(&mut got) {}
        assert!(last.next_into(&mut got).is_err());
        // A record length that runs past the batch is refused by the split itself.
        let mut cut = words[..n].to_vec();
        as_bytes_mut(&mut cut)[HEAD + offset_of!(ViewRecord, bytes)..][..4].copy_from_slice(&u32::MAX.to_ne_bytes());
        assert!(ViewBatchReader::new(&cut).unwrap().split(2).is_err());
    }

    #[test]
    fn an_empty_batch_is_a_stop_and_a_full_buffer_refuses_more() {
        let mut words = vec![0u64; view_batch_words(1)];
        let n = ViewBatchWriter::new(0).finish(&mut words, 1, STOP_TICK);
        let r = ViewBatchReader::new(&words[..n]).unwrap();
        assert_eq!((r.header().tick, r.header().n_views, r.header().bytes as usize), (STOP_TICK, 0, HEAD));
        let mut w = ViewBatchWriter::new(0);
        w.push(&mut words, &view(0, 32, 64, 64, true)).unwrap();
        assert_eq!(w.push(&mut words, &view(1, 0, 0, 0, false)), Err(BatchError::Full));
    }

    #[test]
    fn malformed_batches_are_refused() {
        let mut words = vec![0u64; view_batch_words(1)];
        let mut w = ViewBatchWriter::new(0);
        w.push(&mut words, &view(0, 2, 1, 1, false)).unwrap();
        let n = w.finish(&mut words, 0, 0);
        let mut v = View::boxed();
        // Cut short.
        assert!(matches!(ViewBatchReader::new(&words[..n - 1]), Err(BatchError::Short { .. })));
        // A count beyond its capacity (n_neighbours of the first record).
        let mut bad = words[..n].to_vec();
        as_bytes_mut(&mut bad)[HEAD + 4..HEAD + 8].copy_from_slice(&999u32.to_le_bytes());
        assert!(matches!(ViewBatchReader::new(&bad).unwrap().next_into(&mut v), Err(BatchError::Malformed(_))));
        // Counts that disagree with the record's length.
        let mut bad = words[..n].to_vec();
        as_bytes_mut(&mut bad)[HEAD + 4..HEAD + 8].copy_from_slice(&3u32.to_le_bytes());
        assert!(matches!(ViewBatchReader::new(&bad).unwrap().next_into(&mut v), Err(BatchError::Malformed(_))));
        // More views said than there are.
        let mut bad = words[..n].to_vec();
        as_bytes_mut(&mut bad)[offset_of!(ViewBatch, n_views)..][..4].copy_from_slice(&2u32.to_le_bytes());
        let mut r = ViewBatchReader::new(&bad).unwrap();
        r.next_into(&mut v).unwrap().unwrap();
        assert!(r.next_into(&mut v).is_err());
        // A length past the words.
        let mut bad = words[..n].to_vec();
        as_bytes_mut(&mut bad)[offset_of!(ViewBatch, bytes)..][..4]
            .copy_from_slice(&((n as u32 + 1) * 8).to_le_bytes());
        assert!(matches!(ViewBatchReader::new(&bad), Err(BatchError::Short { .. })));
    }

    #[test]
    fn commands_are_read_and_written_in_place() {
        let mut words = vec![0u64; command_batch_words(3)];
        {
            let (h, cs) = commands_mut(&mut words, 3);
            (h.version, h.agent, h.tick) = (WIRE_VERSION, 1, 9);
            for (k, c) in cs.iter_mut().enumerate() {
                c.uav = 10 + k as u32;
                c.v_c = k as f64;
            }
        }
        let (h, cs) = commands(&words, 3).unwrap();
        assert_eq!((h.agent, h.tick, h.n_commands), (1, 9, 3));
        assert_eq!(cs.iter().map(|c| c.uav).collect::<Vec<_>>(), [10, 11, 12]);
        assert!(matches!(commands(&words, 2), Err(BatchError::Malformed(_))));
        assert!(matches!(commands(&words[..words.len() - 1], 3), Err(BatchError::Short { .. })));
        assert!(matches!(commands(&words[..2], 3), Err(BatchError::Short { .. })));
    }

    #[test]
    fn layouts_are_pinned() {
        assert_eq!(HEAD, 48 + 552);
        assert_eq!(offset_of!(ViewBatch, params), 48);
        assert_eq!(RECORD, 176);
        assert_eq!(offset_of!(ViewRecord, own), 24);
        assert_eq!(offset_of!(ViewRecord, own_params), 104);
        assert_eq!(STATE_HEAD, 96);
        assert_eq!(CMD_HEAD, 24);
    }
}
