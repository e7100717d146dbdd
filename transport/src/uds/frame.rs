//! Frames of the Unix-domain-socket baseline transport: bincode over a length prefix. This is
//! the only module that uses bincode (pinned; it is marked unmaintained upstream). Views and
//! commands travel as the same per-agent batches as over shared memory (`model::batch`).
use serde::{Deserialize, Serialize};

/// One message on the socket.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
pub enum Frame {
    /// Agent → host once per UAV after connecting.
    Hello { agent: u32, uav: u32, incarnation: u32, secret: [u8; 16] },
    /// Host → agent: the agent's view batch of a tick (`model::batch`, its bytes).
    Views(#[serde(with = "serde_bytes")] Vec<u8>),
    /// Agent → host: a command batch (its bytes).
    Commands(#[serde(with = "serde_bytes")] Vec<u8>),
    /// Host → agent: exit.
    Stop,
}

/// The bytes of the first `n` words of `words`, as a frame carries them.
pub fn frame_bytes(words: &[u64], n: usize) -> Vec<u8> {
    columba_model::batch::as_bytes(&words[..n]).to_vec()
}

/// A frame's bytes back into words (a batch is read in place from 8-aligned words); `None`
/// when they are not whole words.
pub fn words_of(b: &[u8], out: &mut Vec<u64>) -> Option<()> {
    if !b.len().is_multiple_of(8) {
        return None;
    }
    out.clear();
    out.extend(b.chunks_exact(8).map(|w| u64::from_ne_bytes(w.try_into().expect("8 bytes"))));
    Some(())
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
    use columba_model::batch::{ViewBatchReader, ViewBatchWriter, view_batch_words};
    use columba_model::wire::View;

    #[test]
    fn batches_round_trip_through_frames() {
        let s = columba_world::scenario::load("paper").unwrap();
        let mut w = columba_world::world::World::new(&s, 1, columba_world::world::Variant::Pigeon).unwrap();
        w.prepare_tick();
        let mut v = View::boxed();
        w.fill_view(3, &mut v);
        let mut words = vec![0u64; view_batch_words(1)];
        let mut wr = ViewBatchWriter::new(0);
        wr.push(&mut words, &v).unwrap();
        let n = wr.finish(&mut words, 0, 0);
        let bytes = frame_bytes(&words, n);
        let mut buf = Vec::new();
        write_frame(&Frame::Views(bytes.clone()), &mut buf);
        write_frame(&Frame::Stop, &mut buf);
        let partial = buf.len() - 1;
        let mut head = buf[..partial].to_vec();
        let mut got = vec![];
        read_frames(&mut head, |f| got.push(f)).unwrap();
        assert_eq!(got, vec![Frame::Views(bytes.clone())]);
        let mut back = Vec::new();
        words_of(&bytes, &mut back).unwrap();
        assert!(words_of(&bytes[1..], &mut back).is_none());
        let mut r = ViewBatchReader::new(&back).unwrap();
        let mut seen = View::boxed();
        r.next_into(&mut seen).unwrap().unwrap();
        seen.send_stamp_ns = v.send_stamp_ns;
        assert_eq!(*seen, *v);
    }
}
