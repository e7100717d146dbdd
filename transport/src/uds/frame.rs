//! Frames of the Unix-domain-socket baseline transport: bincode over a length prefix. This is
//! the only module that uses bincode (pinned; it is marked unmaintained upstream). The view is
//! sent as its fixed part plus only the used neighbour, leader and obstacle entries.
use columba_model::wire::{Body, Command, ObstacleWire, View};
use serde::{Deserialize, Serialize};
use std::mem::{offset_of, size_of};

/// One message on the socket.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub enum Frame {
    /// Agent → host once per UAV after connecting.
    Hello { agent: u32, uav: u32, incarnation: u32, secret: [u8; 16] },
    /// Host → agent: a view (compact bytes, see [`encode_view`]).
    View(#[serde(with = "serde_bytes")] Vec<u8>),
    /// Agent → host: a command (its bytes).
    Command(#[serde(with = "serde_bytes")] Vec<u8>),
    /// Host → agent: exit.
    Stop,
}

fn bytes_of<T>(v: &T) -> &[u8] {
    // SAFETY: T is one of the #[repr(C)] wire types, plain numbers with explicit padding.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

fn bytes_of_slice<T>(v: &[T]) -> &[u8] {
    // SAFETY: as above, for a slice of them.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}

/// The view's fixed part (up to the neighbour array) and its used entries.
pub fn encode_view(v: &View, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&bytes_of(v)[..offset_of!(View, neighbours)]);
    out.extend_from_slice(bytes_of_slice(v.neighbours()));
    out.extend_from_slice(bytes_of_slice(v.extra_leaders()));
    out.extend_from_slice(bytes_of_slice(v.obstacles()));
}

/// Rebuilds a view from [`encode_view`]'s bytes; `None` if they do not fit.
pub fn decode_view(b: &[u8], v: &mut View) -> Option<()> {
    let fixed = offset_of!(View, neighbours);
    if b.len() < fixed {
        return None;
    }
    // SAFETY: writing plain bytes into a #[repr(C)] value of plain numbers.
    unsafe {
        std::ptr::copy_nonoverlapping(b.as_ptr(), (v as *mut View).cast::<u8>(), fixed);
    }
    let (nn, ne, no) = (v.n_neighbours as usize, v.n_extra_leaders as usize, v.n_obstacles as usize);
    let need = fixed + (nn + ne) * size_of::<Body>() + no * size_of::<ObstacleWire>();
    if nn > v.neighbours.len() || ne > v.extra_leaders.len() || no > v.obstacles.len() || b.len() != need {
        return None;
    }
    let mut off = fixed;
    // SAFETY: the lengths were checked above; destinations are arrays of plain numbers.
    unsafe {
        let copy = |dst: *mut u8, len: usize, off: &mut usize| {
            std::ptr::copy_nonoverlapping(b.as_ptr().add(*off), dst, len);
            *off += len;
        };
        copy(v.neighbours.as_mut_ptr().cast(), nn * size_of::<Body>(), &mut off);
        copy(v.extra_leaders.as_mut_ptr().cast(), ne * size_of::<Body>(), &mut off);
        copy(v.obstacles.as_mut_ptr().cast(), no * size_of::<ObstacleWire>(), &mut off);
    }
    Some(())
}

pub fn encode_command(c: &Command) -> Vec<u8> {
    bytes_of(c).to_vec()
}

pub fn decode_command(b: &[u8]) -> Option<Command> {
    if b.len() != size_of::<Command>() {
        return None;
    }
    let mut c = Command::zeroed();
    // SAFETY: exact size, plain numbers.
    unsafe { std::ptr::copy_nonoverlapping(b.as_ptr(), (&mut c as *mut Command).cast::<u8>(), b.len()) };
    Some(c)
}

/// Appends a length-prefixed bincode frame to `out`.
pub fn write_frame(f: &Frame, out: &mut Vec<u8>) {
    let body = bincode::serialize(f).expect("frames serialise");
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&body);
}

/// Takes complete frames off the front of `buf`.
pub fn read_frames(buf: &mut Vec<u8>, mut f: impl FnMut(Frame)) -> Result<(), String> {
    let mut off = 0;
    while buf.len() - off >= 4 {
        let len = u32::from_le_bytes(buf[off..off + 4].try_into().expect("4 bytes")) as usize;
        if buf.len() - off - 4 < len {
            break;
        }
        let frame: Frame = bincode::deserialize(&buf[off + 4..off + 4 + len]).map_err(|e| format!("bad frame: {e}"))?;
        f(frame);
        off += 4 + len;
    }
    buf.drain(..off);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_and_commands_round_trip() {
        let s = columba_world::scenario::load("paper").unwrap();
        let mut w = columba_world::world::World::new(&s, 1, columba_world::world::Variant::Pigeon).unwrap();
        w.prepare_tick();
        let mut v = View::boxed();
        w.fill_view(3, &mut v);
        let mut bytes = Vec::new();
        encode_view(&v, &mut bytes);
        let mut back = View::boxed();
        decode_view(&bytes, &mut back).unwrap();
        assert_eq!(*back, *v);
        assert!(decode_view(&bytes[..bytes.len() - 1], &mut back).is_none());
        let mut buf = Vec::new();
        write_frame(&Frame::View(bytes.clone()), &mut buf);
        write_frame(&Frame::Stop, &mut buf);
        let partial = buf.len() - 1;
        let mut head = buf[..partial].to_vec();
        let mut got = vec![];
        read_frames(&mut head, |f| got.push(f)).unwrap();
        assert_eq!(got, vec![Frame::View(bytes)]);
        let mut c = Command::zeroed();
        c.v_c = 17.5;
        assert_eq!(decode_command(&encode_command(&c)).unwrap(), c);
    }
}
