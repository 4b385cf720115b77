//! The benchmark's message: a sequence number and two stamps, then filler bytes up to the
//! payload size. One `#[repr(C)]` type per size for iceoryx2; the same layout as bytes for
//! sockets and pipes.

use std::fmt;
use std::mem::{offset_of, size_of};

use iceoryx2::prelude::*;
use shm_types::{PlantState, Weights};

/// Bytes of the frame's head (`seq`, `t_send_ns`, `t_recv_b_ns`); the rest is filler.
pub const HEAD_BYTES: usize = 24;

/// Sequence number that tells the echo side to stop (iceoryx2 transports; streams just close).
pub const SEQ_STOP: u64 = u64::MAX;

/// One benchmark message of `HEAD_BYTES + N` bytes.
///
/// Every field is an integer or a byte array, so every bit pattern is a valid `Frame`: a sender
/// writes only the head into a loaned shared-memory sample and never touches the filler.
#[derive(ZeroCopySend)]
#[repr(C)]
pub struct Frame<const N: usize> {
    /// Ping number (the echo carries the ping's), `SEQ_STOP` to end.
    pub seq: u64,
    /// When side A started sending the ping [ns, CLOCK_MONOTONIC].
    pub t_send_ns: u64,
    /// When side B had received the ping [ns, CLOCK_MONOTONIC]; 0 in a ping.
    pub t_recv_b_ns: u64,
    /// Filler up to the payload size, never written after the memory was first mapped.
    pub fill: [u8; N],
}

// Manual: a derived `Debug` would print up to a MiB of filler.
impl<const N: usize> fmt::Debug for Frame<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Frame")
            .field("bytes", &(HEAD_BYTES + N))
            .field("seq", &self.seq)
            .field("t_send_ns", &self.t_send_ns)
            .field("t_recv_b_ns", &self.t_recv_b_ns)
            .finish_non_exhaustive()
    }
}

/// The head of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stamps {
    /// Ping number.
    pub seq: u64,
    /// When A started sending (ns).
    pub t_send_ns: u64,
    /// When B had received (ns) (0 in a ping).
    pub t_recv_b_ns: u64,
}

impl<const N: usize> Frame<N> {
    /// The head.
    pub fn stamps(&self) -> Stamps {
        Stamps {
            seq: self.seq,
            t_send_ns: self.t_send_ns,
            t_recv_b_ns: self.t_recv_b_ns,
        }
    }

    /// Writes the head of the frame at `frame` in place, leaving the filler untouched (no
    /// frame is built on the stack, nothing is copied).
    ///
    /// # Safety
    ///
    /// `frame` must be valid for writes of `Frame<N>` and properly aligned.
    pub unsafe fn write_head(frame: *mut Self, s: Stamps) {
        // SAFETY: the caller guarantees `frame` is valid and aligned; the field places are
        // derived without creating references to the (possibly never written) filler.
        unsafe {
            (&raw mut (*frame).seq).write(s.seq);
            (&raw mut (*frame).t_send_ns).write(s.t_send_ns);
            (&raw mut (*frame).t_recv_b_ns).write(s.t_recv_b_ns);
        }
    }
}

/// The payload sizes of the matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum Payload {
    /// `size_of::<shm_types::PlantState>()`.
    PlantState,
    /// `size_of::<shm_types::Weights>()`.
    Weights,
    /// 64 KiB.
    #[value(name = "64k")]
    Kib64,
    /// 1 MiB.
    #[value(name = "1m")]
    Mib1,
}

/// Bytes of a `PlantState`.
pub const PLANT_BYTES: usize = size_of::<PlantState>();
/// Bytes of a `Weights`.
pub const WEIGHTS_BYTES: usize = size_of::<Weights>();
/// 64 KiB.
pub const KIB64_BYTES: usize = 64 * 1024;
/// 1 MiB.
pub const MIB1_BYTES: usize = 1024 * 1024;

/// Filler length of the frame of each size.
pub const PLANT_FILL: usize = PLANT_BYTES - HEAD_BYTES;
/// Filler of the `Weights`-sized frame.
pub const WEIGHTS_FILL: usize = WEIGHTS_BYTES - HEAD_BYTES;
/// Filler of the 64 KiB frame.
pub const KIB64_FILL: usize = KIB64_BYTES - HEAD_BYTES;
/// Filler of the 1 MiB frame.
pub const MIB1_FILL: usize = MIB1_BYTES - HEAD_BYTES;

// Each frame is exactly its payload size (a message size that is not a multiple of 8 would
// get padding and fail here, at compile time).
const _: () = assert!(size_of::<Frame<PLANT_FILL>>() == PLANT_BYTES);
const _: () = assert!(size_of::<Frame<WEIGHTS_FILL>>() == WEIGHTS_BYTES);
const _: () = assert!(size_of::<Frame<KIB64_FILL>>() == KIB64_BYTES);
const _: () = assert!(size_of::<Frame<MIB1_FILL>>() == MIB1_BYTES);

/// Runs `$body` with `$n` bound to the frame filler length of `$payload` (a const generic
/// argument needs a compile-time constant).
macro_rules! with_fill {
    ($payload:expr, $n:ident => $body:expr) => {
        match $payload {
            $crate::frame::Payload::PlantState => {
                const $n: usize = $crate::frame::PLANT_FILL;
                $body
            }
            $crate::frame::Payload::Weights => {
                const $n: usize = $crate::frame::WEIGHTS_FILL;
                $body
            }
            $crate::frame::Payload::Kib64 => {
                const $n: usize = $crate::frame::KIB64_FILL;
                $body
            }
            $crate::frame::Payload::Mib1 => {
                const $n: usize = $crate::frame::MIB1_FILL;
                $body
            }
        }
    };
}
pub(crate) use with_fill;

impl Payload {
    /// Every size, smallest first.
    pub const ALL: [Payload; 4] = [
        Payload::PlantState,
        Payload::Weights,
        Payload::Kib64,
        Payload::Mib1,
    ];

    /// Message size in bytes.
    pub fn bytes(self) -> usize {
        match self {
            Payload::PlantState => PLANT_BYTES,
            Payload::Weights => WEIGHTS_BYTES,
            Payload::Kib64 => KIB64_BYTES,
            Payload::Mib1 => MIB1_BYTES,
        }
    }

    /// Short name (also the command-line value).
    pub fn name(self) -> &'static str {
        match self {
            Payload::PlantState => "plant-state",
            Payload::Weights => "weights",
            Payload::Kib64 => "64k",
            Payload::Mib1 => "1m",
        }
    }

    /// Table label, e.g. `PlantState 232 B`.
    pub fn label(self) -> String {
        match self {
            Payload::PlantState => format!("PlantState {PLANT_BYTES} B"),
            Payload::Weights => format!("Weights {WEIGHTS_BYTES} B"),
            Payload::Kib64 => "64 KiB".to_string(),
            Payload::Mib1 => "1 MiB".to_string(),
        }
    }
}

/// Offsets of the head fields in a frame, shared by the byte encoding of sockets and pipes.
const SEQ_AT: usize = offset_of!(Frame<0>, seq);
const SEND_AT: usize = offset_of!(Frame<0>, t_send_ns);
const RECV_AT: usize = offset_of!(Frame<0>, t_recv_b_ns);

/// Writes the head into the first `HEAD_BYTES` of a stream buffer (same layout as [`Frame`]).
pub fn put_head(buf: &mut [u8], s: Stamps) {
    buf[SEQ_AT..SEQ_AT + 8].copy_from_slice(&s.seq.to_ne_bytes());
    buf[SEND_AT..SEND_AT + 8].copy_from_slice(&s.t_send_ns.to_ne_bytes());
    buf[RECV_AT..RECV_AT + 8].copy_from_slice(&s.t_recv_b_ns.to_ne_bytes());
}

/// Reads the head from the first `HEAD_BYTES` of a stream buffer.
pub fn get_head(buf: &[u8]) -> Stamps {
    let word = |at: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&buf[at..at + 8]);
        u64::from_ne_bytes(b)
    };
    Stamps {
        seq: word(SEQ_AT),
        t_send_ns: word(SEND_AT),
        t_recv_b_ns: word(RECV_AT),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, MaybeUninit};

    #[test]
    fn frames_have_the_payload_size_and_the_head_first() {
        assert_eq!(size_of::<Frame<PLANT_FILL>>(), Payload::PlantState.bytes());
        assert_eq!(size_of::<Frame<WEIGHTS_FILL>>(), Payload::Weights.bytes());
        assert_eq!(size_of::<Frame<KIB64_FILL>>(), 65_536);
        assert_eq!(size_of::<Frame<MIB1_FILL>>(), 1_048_576);
        assert_eq!((SEQ_AT, SEND_AT, RECV_AT), (0, 8, 16));
        assert_eq!(offset_of!(Frame<KIB64_FILL>, fill), HEAD_BYTES);
        assert_eq!(align_of::<Frame<MIB1_FILL>>(), 8);
        let sizes: Vec<usize> = Payload::ALL.iter().map(|p| p.bytes()).collect();
        assert!(sizes.windows(2).all(|w| w[0] < w[1]), "{sizes:?}");
    }

    #[test]
    fn write_head_touches_only_the_head() {
        let mut m = MaybeUninit::<Frame<16>>::zeroed();
        let p = m.as_mut_ptr();
        // SAFETY: `p` points to a local, aligned, zeroed frame.
        unsafe {
            (&raw mut (*p).fill).write([7u8; 16]);
            Frame::write_head(
                p,
                Stamps {
                    seq: 3,
                    t_send_ns: 11,
                    t_recv_b_ns: 12,
                },
            );
        }
        // SAFETY: fully written above (zeroed, then every field set).
        let f = unsafe { m.assume_init() };
        assert_eq!(
            f.stamps(),
            Stamps {
                seq: 3,
                t_send_ns: 11,
                t_recv_b_ns: 12
            }
        );
        assert_eq!(f.fill, [7u8; 16]);
        assert!(format!("{f:?}").contains("seq: 3"));
    }

    #[test]
    fn stream_head_round_trips_in_frame_layout() {
        let s = Stamps {
            seq: 5,
            t_send_ns: 1_000_000_007,
            t_recv_b_ns: u64::MAX - 1,
        };
        let mut buf = vec![0xA5u8; PLANT_BYTES];
        put_head(&mut buf, s);
        assert_eq!(get_head(&buf), s);
        assert!(buf[HEAD_BYTES..].iter().all(|b| *b == 0xA5));
        assert_eq!(&buf[8..16], &s.t_send_ns.to_ne_bytes());
    }

    #[test]
    fn the_dispatch_picks_the_matching_frame() {
        for p in Payload::ALL {
            let got = with_fill!(p, N => size_of::<Frame<N>>());
            assert_eq!(got, p.bytes(), "{p:?}");
        }
    }
}
