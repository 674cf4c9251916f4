//! Fixed-size, NUL-terminated UTF-8 strings for shared memory.

use crate::{NAME_CAP, TEXT_CAP};
use iceoryx2::prelude::ZeroCopySend;

/// What is wrong with a fixed-size string.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TextError {
    /// The string is empty.
    #[error("empty name")]
    Empty,
    /// The string does not fit (including its NUL).
    #[error("{len} bytes, at most {max} allowed")]
    TooLong {
        /// Length of the input in bytes.
        len: usize,
        /// Maximum length.
        max: usize,
    },
    /// No NUL terminator inside the buffer.
    #[error("not NUL-terminated")]
    NotTerminated,
    /// Not UTF-8.
    #[error("not valid UTF-8 (byte {0})")]
    NotUtf8(usize),
    /// Contains a control character.
    #[error("contains a control character")]
    Control,
}

macro_rules! fixed_str {
    ($(#[$doc:meta])* $name:ident, $cap:expr, $tn:literal) => {
        $(#[$doc])*
        #[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
        #[repr(C)]
        #[type_name($tn)]
        pub struct $name {
            /// UTF-8 bytes, NUL-terminated and NUL-padded.
            pub bytes: [u8; $cap],
        }

        impl $name {
            /// Capacity in bytes of the text (without the NUL).
            pub const MAX_LEN: usize = $cap - 1;

            /// The empty string.
            pub const fn empty() -> Self {
                Self { bytes: [0; $cap] }
            }

            /// Copies `s`; errors when it does not fit.
            pub fn new(s: &str) -> Result<Self, TextError> {
                if s.len() > Self::MAX_LEN {
                    return Err(TextError::TooLong { len: s.len(), max: Self::MAX_LEN });
                }
                let mut out = Self::empty();
                out.bytes[..s.len()].copy_from_slice(s.as_bytes());
                Ok(out)
            }

            /// Copies `s`, cutting it at a character boundary when it is too long (for messages).
            pub fn truncated(s: &str) -> Self {
                let mut end = s.len().min(Self::MAX_LEN);
                while !s.is_char_boundary(end) {
                    end -= 1;
                }
                let mut out = Self::empty();
                out.bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
                out
            }

            /// The text, checked: NUL-terminated UTF-8.
            pub fn as_str(&self) -> Result<&str, TextError> {
                let len = self.bytes.iter().position(|&b| b == 0).ok_or(TextError::NotTerminated)?;
                core::str::from_utf8(&self.bytes[..len]).map_err(|e| TextError::NotUtf8(e.valid_up_to()))
            }

            /// The text, or a placeholder when it is invalid (for logs and messages).
            pub fn to_string_lossy(&self) -> String {
                let len = self.bytes.iter().position(|&b| b == 0).unwrap_or(self.bytes.len());
                String::from_utf8_lossy(&self.bytes[..len]).into_owned()
            }

            /// Checks it is a usable identifier: non-empty, terminated, UTF-8, no control characters.
            pub fn validate_name(&self) -> Result<&str, TextError> {
                let s = self.as_str()?;
                if s.is_empty() {
                    return Err(TextError::Empty);
                }
                if s.chars().any(char::is_control) {
                    return Err(TextError::Control);
                }
                Ok(s)
            }
        }

        impl core::fmt::Debug for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                write!(f, "{:?}", self.to_string_lossy())
            }
        }

        impl Default for $name {
            fn default() -> Self {
                Self::empty()
            }
        }
    };
}

fixed_str!(
    /// A name: at most 63 bytes of UTF-8 plus NUL (skills, dimensions).
    Name,
    NAME_CAP,
    "mimic::Name"
);
fixed_str!(
    /// A human-readable sentence: at most 255 bytes of UTF-8 plus NUL.
    Text,
    TEXT_CAP,
    "mimic::Text"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_limits() {
        let n = Name::new("angle").unwrap();
        assert_eq!(n.as_str().unwrap(), "angle");
        assert_eq!(
            Name::new(&"x".repeat(63)).unwrap().as_str().unwrap().len(),
            63
        );
        assert!(matches!(
            Name::new(&"x".repeat(64)),
            Err(TextError::TooLong { .. })
        ));
        assert_eq!(Name::empty().validate_name(), Err(TextError::Empty));
        let mut bad = Name::empty();
        bad.bytes = [b'a'; NAME_CAP];
        assert_eq!(bad.as_str(), Err(TextError::NotTerminated));
        bad.bytes[0] = 0xff;
        bad.bytes[5] = 0;
        assert!(matches!(bad.as_str(), Err(TextError::NotUtf8(0))));
        // truncation keeps whole characters
        let t = Text::truncated(&"é".repeat(200));
        assert!(t.as_str().unwrap().len() <= 255);
    }
}
