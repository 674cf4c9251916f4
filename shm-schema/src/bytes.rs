//! The messages as bytes, for transports that are not shared memory (the Zenoh bridge).
//!
//! A message travels as its own `#[repr(C)]` layout, header and protocol version included, so
//! a peer on another host validates exactly what a local peer would (`validate`). Only the
//! skill message may travel shortened: its weight covariance is read up to `K(K+1)/2` entries,
//! so [`wire_bytes`] stops after the used part ([`SkillMessage::wire_len`]) and
//! [`read_boxed`] zero-fills what was left off.

use crate::{
    packed_len, CommandRequest, CommandResponse, EventMsg, SchemaError, SkillAck, SkillMessage,
    TelemetryMsg,
};

/// A message whose bytes are its whole value.
///
/// # Safety
/// Implement only for `#[repr(C)]` plain data without pointers or references for which every
/// bit pattern is a valid value (enums travel as `u32` codes), as every type of this crate is.
pub unsafe trait Plain: Copy + 'static {
    /// The shortest prefix a peer may send (the whole message, except for [`SkillMessage`]).
    const MIN_WIRE_LEN: usize = core::mem::size_of::<Self>();
    /// The message's name in errors.
    const NAME: &'static str;

    /// How many leading bytes carry this value (the rest is never read).
    fn wire_len(&self) -> usize {
        core::mem::size_of::<Self>()
    }
}

// SAFETY: each is #[repr(C)] plain data of numbers, fixed arrays and byte-array texts; enums
// travel as u32 codes decoded with `from_u32`.
unsafe impl Plain for CommandRequest {
    const NAME: &'static str = "CommandRequest";
}
// SAFETY: as above.
unsafe impl Plain for CommandResponse {
    const NAME: &'static str = "CommandResponse";
}
// SAFETY: as above.
unsafe impl Plain for SkillAck {
    const NAME: &'static str = "SkillAck";
}
// SAFETY: as above.
unsafe impl Plain for TelemetryMsg {
    const NAME: &'static str = "TelemetryMsg";
}
// SAFETY: as above.
unsafe impl Plain for EventMsg {
    const NAME: &'static str = "EventMsg";
}
// SAFETY: as above.
unsafe impl Plain for SkillMessage {
    const MIN_WIRE_LEN: usize = core::mem::offset_of!(SkillMessage, sigma_w_packed);
    const NAME: &'static str = "SkillMessage";

    fn wire_len(&self) -> usize {
        SkillMessage::wire_len(self)
    }
}

impl SkillMessage {
    /// Bytes up to the end of the used part of the covariance: everything the daemon reads
    /// (counts clamped to capacity, as [`SkillMessage::n_weights`] does).
    pub fn wire_len(&self) -> usize {
        Self::MIN_WIRE_LEN + packed_len(self.n_weights()) * core::mem::size_of::<f64>()
    }
}

/// The bytes a transport sends for `msg`: its layout up to [`Plain::wire_len`].
pub fn wire_bytes<T: Plain>(msg: &T) -> &[u8] {
    // SAFETY: `msg` is a live value of a plain type; its first `wire_len() <= size_of::<T>()`
    // bytes are read as bytes, as iceoryx2 copies them into shared memory.
    unsafe {
        core::slice::from_raw_parts(
            (msg as *const T).cast::<u8>(),
            msg.wire_len().min(core::mem::size_of::<T>()),
        )
    }
}

/// A message from bytes a transport received: at least [`Plain::MIN_WIRE_LEN`] and at most the
/// whole layout; bytes left off are zero. Only the length is checked here: the message's own
/// `validate` comes next, exactly as for a message out of shared memory.
pub fn read_boxed<T: Plain>(bytes: &[u8]) -> Result<Box<T>, SchemaError> {
    let size = core::mem::size_of::<T>();
    if bytes.len() < T::MIN_WIRE_LEN || bytes.len() > size {
        return Err(SchemaError::Inconsistent(format!(
            "a {} is {} bytes (at least {}), got {}",
            T::NAME,
            size,
            T::MIN_WIRE_LEN,
            bytes.len()
        )));
    }
    let mut boxed = Box::<T>::new_zeroed();
    // SAFETY: the allocation holds `size >= bytes.len()` bytes; zero bytes and any copied bytes
    // are a valid `T` (the `Plain` contract).
    unsafe {
        core::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            boxed.as_mut_ptr().cast::<u8>(),
            bytes.len(),
        );
        Ok(boxed.assume_init())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CommandKind, Header, PROTOCOL_VERSION};

    #[test]
    fn a_command_survives_its_bytes_and_wrong_lengths_are_named() {
        let mut r = CommandRequest::new(42, CommandKind::Gripper);
        r.gripper_width_m = 0.03;
        let back = read_boxed::<CommandRequest>(wire_bytes(&r)).unwrap();
        assert_eq!(*back, r);
        assert_eq!(back.validate().unwrap(), CommandKind::Gripper);
        let short = &wire_bytes(&r)[..10];
        let e = read_boxed::<CommandRequest>(short).unwrap_err().to_string();
        assert!(e.contains("CommandRequest") && e.contains("got 10"), "{e}");
    }

    #[test]
    fn a_foreign_version_is_refused_by_validate_after_decoding() {
        let mut r = CommandRequest::new(1, CommandKind::Status);
        r.header = Header {
            version: PROTOCOL_VERSION + 1,
            ..r.header
        };
        let back = read_boxed::<CommandRequest>(wire_bytes(&r)).unwrap();
        assert!(matches!(
            back.validate(),
            Err(SchemaError::VersionMismatch { .. })
        ));
    }

    #[test]
    fn a_skill_travels_up_to_its_used_covariance_and_comes_back_equal() {
        let mut m = SkillMessage::new_boxed();
        let k = 3 * 18;
        let mu: Vec<f64> = (0..k).map(|i| i as f64 * 1e-3).collect();
        m.fill_used(
            3,
            "angle",
            &["x", "y", "z"],
            18,
            0.01,
            2.0,
            [1.0, 0.0, 0.0, 0.0],
            &mu,
            |i, j| if i == j { 1e-4 } else { 0.0 },
            |i, j| if i == j { 1e-6 } else { 0.0 },
        )
        .unwrap();
        let bytes = wire_bytes(&*m);
        assert_eq!(
            bytes.len(),
            core::mem::offset_of!(SkillMessage, sigma_w_packed) + packed_len(k) * 8
        );
        assert!(bytes.len() < core::mem::size_of::<SkillMessage>() / 10);
        let back = read_boxed::<SkillMessage>(bytes).unwrap();
        back.validate().unwrap();
        assert_eq!(
            back.sigma_w_packed[..packed_len(k)],
            m.sigma_w_packed[..packed_len(k)]
        );
        assert_eq!(back.mu_w, m.mu_w);
        assert!(back.sigma_w_packed[packed_len(k)..]
            .iter()
            .all(|v| *v == 0.0));
    }
}
