//! A message on the wire between bridges: a small header that says what it is and who sent it,
//! then the contract's bytes unchanged (the `#[repr(C)]` struct as it lies in shared memory).
//!
//! | bytes | field |
//! | ---: | --- |
//! | 4 | magic `XCVB` |
//! | 2 | frame version (1), little-endian |
//! | 2 | flags: bit 0 = the payload is little-endian |
//! | 32 | payload type name (`xcav.v<N>.<Message>`), NUL-padded |
//! | 4 | payload size, little-endian |
//! | 8 | source id (random per bridge start), little-endian |
//! | 32 | source name (the sending bridge's `name`), NUL-padded |
//! | n | payload |
//!
//! A receiver checks every field against the topic it expects: a frame of another type, size,
//! byte order or frame version is refused, never reinterpreted.

use shm_types::{Message, Name32};

/// The frame's first bytes.
pub const MAGIC: [u8; 4] = *b"XCVB";
/// The frame layout's version.
pub const FRAME_VERSION: u16 = 1;
/// Flag: the payload's numbers are little-endian.
const FLAG_LITTLE_ENDIAN: u16 = 1;
const NAME_LEN: usize = 32;
/// Bytes before the payload.
pub const HEADER_LEN: usize = 4 + 2 + 2 + NAME_LEN + 4 + 8 + NAME_LEN;

/// Who sent a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Source {
    /// Random per bridge start: a restarted bridge is a new source.
    pub id: u64,
    /// The bridge's configured name.
    pub name: Name32,
}

/// Why a frame was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Shorter than its header says.
    #[error("{len} bytes is too short for a frame of {need}")]
    Short {
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// Not a bridge frame.
    #[error("not an xcav bridge frame (magic {0:02x?})")]
    Magic([u8; 4]),
    /// Another frame layout.
    #[error("frame version {got}, this bridge speaks {FRAME_VERSION}")]
    Version {
        /// The sender's version.
        got: u16,
    },
    /// The payload's byte order is not this host's.
    #[error("the payload's byte order is not this host's")]
    ByteOrder,
    /// Another message type than the topic's.
    #[error("payload type `{got}`, the topic carries `{expected}`")]
    Type {
        /// The topic's type name.
        expected: &'static str,
        /// The frame's.
        got: String,
    },
    /// Another payload size than the topic's.
    #[error("payload of {got} bytes, `{type_name}` has {expected}")]
    Size {
        /// The type.
        type_name: &'static str,
        /// Its size here.
        expected: usize,
        /// The frame's.
        got: usize,
    },
}

fn host_flags() -> u16 {
    if cfg!(target_endian = "little") {
        FLAG_LITTLE_ENDIAN
    } else {
        0
    }
}

fn name_bytes(s: &str) -> [u8; NAME_LEN] {
    let mut b = [0u8; NAME_LEN];
    for (d, s) in b.iter_mut().zip(s.bytes()) {
        *d = s;
    }
    b
}

/// The message's bytes as they lie in shared memory.
fn payload_bytes<T: Message>(msg: &T) -> &[u8] {
    // SAFETY: every contract message is `#[repr(C)]` plain data without hidden padding
    // (shm-types' `fields_are_contiguous_without_hidden_padding` test), so all its bytes are
    // initialised; the slice lives as long as the borrow of `msg`.
    unsafe { std::slice::from_raw_parts((msg as *const T).cast::<u8>(), size_of::<T>()) }
}

/// Writes the frame of `msg` from `source` into `out` (cleared first).
pub fn encode<T: Message>(msg: &T, source: &Source, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FRAME_VERSION.to_le_bytes());
    out.extend_from_slice(&host_flags().to_le_bytes());
    out.extend_from_slice(&name_bytes(T::TYPE_NAME));
    out.extend_from_slice(&(size_of::<T>() as u32).to_le_bytes());
    out.extend_from_slice(&source.id.to_le_bytes());
    out.extend_from_slice(&name_bytes(source.name.as_str()));
    out.extend_from_slice(payload_bytes(msg));
}

fn field<const N: usize>(bytes: &[u8], at: usize) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&bytes[at..at + N]);
    a
}

/// Reads a frame that must carry a `T`.
pub fn decode<T: Message>(bytes: &[u8]) -> Result<(Source, T), FrameError> {
    if bytes.len() < HEADER_LEN {
        return Err(FrameError::Short {
            len: bytes.len(),
            need: HEADER_LEN,
        });
    }
    let magic: [u8; 4] = field(bytes, 0);
    if magic != MAGIC {
        return Err(FrameError::Magic(magic));
    }
    let version = u16::from_le_bytes(field(bytes, 4));
    if version != FRAME_VERSION {
        return Err(FrameError::Version { got: version });
    }
    if u16::from_le_bytes(field(bytes, 6)) & FLAG_LITTLE_ENDIAN != host_flags() {
        return Err(FrameError::ByteOrder);
    }
    let type_name: [u8; NAME_LEN] = field(bytes, 8);
    if type_name != name_bytes(T::TYPE_NAME) {
        let end = type_name.iter().position(|b| *b == 0).unwrap_or(NAME_LEN);
        return Err(FrameError::Type {
            expected: T::TYPE_NAME,
            got: String::from_utf8_lossy(&type_name[..end]).into_owned(),
        });
    }
    let size = u32::from_le_bytes(field(bytes, 40)) as usize;
    if size != size_of::<T>() {
        return Err(FrameError::Size {
            type_name: T::TYPE_NAME,
            expected: size_of::<T>(),
            got: size,
        });
    }
    let need = HEADER_LEN + size;
    if bytes.len() != need {
        return Err(FrameError::Short {
            len: bytes.len(),
            need,
        });
    }
    let id = u64::from_le_bytes(field(bytes, 44));
    let name_raw: [u8; NAME_LEN] = field(bytes, 52);
    let end = name_raw.iter().position(|b| *b == 0).unwrap_or(NAME_LEN);
    let name = Name32::new(std::str::from_utf8(&name_raw[..end]).unwrap_or("?"));
    let mut msg = T::default();
    // SAFETY: as in `payload_bytes`; every bit pattern is a valid contract message (integers,
    // floats and byte arrays only), and the length was checked to be exactly `size_of::<T>()`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes[HEADER_LEN..].as_ptr(),
            (&mut msg as *mut T).cast::<u8>(),
            size,
        );
    }
    Ok((Source { id, name }, msg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{Command, PlantState, Weights};

    fn source() -> Source {
        Source {
            id: 0x0123_4567_89ab_cdef,
            name: Name32::new("ipc"),
        }
    }

    #[test]
    fn a_message_comes_back_bit_for_bit_with_its_source() {
        let mut s = PlantState::default();
        s.header.seq = u64::MAX;
        s.header.t_pub_ns = 42;
        s.s = [1.25, -0.5, f64::NAN];
        let mut buf = Vec::new();
        encode(&s, &source(), &mut buf);
        assert_eq!(buf.len(), HEADER_LEN + size_of::<PlantState>());
        let (src, back) = decode::<PlantState>(&buf).unwrap();
        assert_eq!(src, source());
        assert_eq!(payload_bytes(&back), payload_bytes(&s));
    }

    #[test]
    fn another_type_size_version_or_order_is_refused() {
        let mut buf = Vec::new();
        encode(&Command::default(), &source(), &mut buf);
        assert!(matches!(
            decode::<PlantState>(&buf),
            Err(FrameError::Type { got, .. }) if got == Command::TYPE_NAME
        ));
        let mut sized = buf.clone();
        sized[40..44].copy_from_slice(&7u32.to_le_bytes());
        assert!(matches!(
            decode::<Command>(&sized),
            Err(FrameError::Size { got: 7, .. })
        ));
        let mut v2 = buf.clone();
        v2[4] = 2;
        assert_eq!(
            decode::<Command>(&v2).unwrap_err(),
            FrameError::Version { got: 2 }
        );
        let mut be = buf.clone();
        be[6] ^= 1;
        assert_eq!(decode::<Command>(&be).unwrap_err(), FrameError::ByteOrder);
        assert!(matches!(
            decode::<Command>(b"hello"),
            Err(FrameError::Short { .. })
        ));
        let mut other = buf.clone();
        other[0] = b'Y';
        assert!(matches!(
            decode::<Command>(&other),
            Err(FrameError::Magic(_))
        ));
        let cut = &buf[..buf.len() - 1];
        assert!(matches!(
            decode::<Command>(cut),
            Err(FrameError::Short { .. })
        ));
        let mut long = buf.clone();
        long.push(0);
        assert!(matches!(
            decode::<Command>(&long),
            Err(FrameError::Short { .. })
        ));
    }

    #[test]
    fn the_largest_message_fits() {
        let w = Weights {
            n_models: 3,
            ..Weights::default()
        };
        let mut buf = Vec::new();
        encode(&w, &source(), &mut buf);
        let (_, back) = decode::<Weights>(&buf).unwrap();
        assert_eq!(back.n_models, 3);
    }
}
