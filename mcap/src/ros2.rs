//! ROS 2 messages in CDR, as a ROS 2 bag (rosbag2's MCAP storage) holds them: only what an
//! imported recording needs, `geometry_msgs/msg/PoseStamped`.

/// Schema name of a ROS 2 `PoseStamped`.
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// Message encoding of ROS 2 messages in a bag.
pub const CDR: &str = "cdr";

/// A decoded `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStamped {
    /// `header.stamp` in nanoseconds.
    pub stamp_ns: u64,
    /// `header.frame_id`.
    pub frame_id: String,
    /// `pose.position` (x, y, z).
    pub position: [f64; 3],
    /// `pose.orientation` (x, y, z, w).
    pub orientation_xyzw: [f64; 4],
}

/// A classic CDR stream with its byte order (the 4-byte encapsulation header excluded:
/// alignment counts from the first byte after it; every value aligns to its own size).
struct Cdr<'a> {
    body: &'a [u8],
    at: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(bytes: &'a [u8]) -> Result<Cdr<'a>, String> {
        if bytes.len() < 4 {
            return Err(format!(
                "{} bytes: too short for a CDR encapsulation header",
                bytes.len()
            ));
        }
        // Encapsulation kinds (DDS-XTypes 7.6.3.1.2): CDR_BE 0, CDR_LE 1, PL_CDR 2/3,
        // CDR2_BE 6, CDR2_LE 7, D_CDR2 8/9, PL_CDR2 10/11. ROS 2 (rosbag2) writes classic CDR;
        // XCDR2 adds length headers for non-final types, which this reader does not decode.
        let little = match (bytes[0], bytes[1]) {
            (0, 0) => false,
            (0, 1) => true,
            (a, b) => {
                return Err(format!(
                    "CDR encapsulation {a:#04x} {b:#04x} is not classic CDR (0x00 0x00 or 0x00 0x01, as ROS 2 writes it)"
                ))
            }
        };
        Ok(Cdr {
            body: &bytes[4..],
            at: 0,
            little,
        })
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        self.at = self.at.div_ceil(N) * N;
        let end = self.at + N;
        let slice = self.body.get(self.at..end).ok_or_else(|| {
            format!(
                "truncated at {what} (needs bytes {}..{end} of a {}-byte body)",
                self.at,
                self.body.len()
            )
        })?;
        self.at = end;
        let mut out = [0u8; N];
        out.copy_from_slice(slice);
        if !self.little {
            out.reverse();
        }
        Ok(out)
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take::<4>(what)?))
    }

    fn i32(&mut self, what: &str) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.take::<4>(what)?))
    }

    fn f64(&mut self, what: &str) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.take::<8>(what)?))
    }

    fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.u32(what)? as usize;
        let end = self.at.checked_add(n).filter(|&e| e <= self.body.len());
        let Some(end) = end else {
            return Err(format!("truncated in {what} (length {n})"));
        };
        // The length counts the terminating NUL.
        let text = &self.body[self.at..end];
        let text = text.strip_suffix(&[0]).unwrap_or(text);
        self.at = end;
        String::from_utf8(text.to_vec()).map_err(|_| format!("{what} is not UTF-8"))
    }
}

/// Decodes one CDR-encoded `geometry_msgs/msg/PoseStamped`; the error says which field failed.
pub fn decode_pose_stamped(bytes: &[u8]) -> Result<PoseStamped, String> {
    let mut c = Cdr::new(bytes)?;
    let sec = c.i32("header.stamp.sec")?;
    let nanosec = c.u32("header.stamp.nanosec")?;
    if sec < 0 || nanosec >= 1_000_000_000 {
        return Err(format!(
            "header.stamp {sec} s {nanosec} ns is not a valid time"
        ));
    }
    let frame_id = c.string("header.frame_id")?;
    let mut position = [0.0; 3];
    for (v, name) in position.iter_mut().zip(["x", "y", "z"]) {
        *v = c.f64(&format!("pose.position.{name}"))?;
    }
    let mut orientation_xyzw = [0.0; 4];
    for (v, name) in orientation_xyzw.iter_mut().zip(["x", "y", "z", "w"]) {
        *v = c.f64(&format!("pose.orientation.{name}"))?;
    }
    Ok(PoseStamped {
        stamp_ns: sec as u64 * crate::NANOS_PER_SECOND + u64::from(nanosec),
        frame_id,
        position,
        orientation_xyzw,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_and_unknown_encodings_are_refused_with_the_field() {
        assert!(decode_pose_stamped(&[0, 1])
            .unwrap_err()
            .contains("too short"));
        assert!(decode_pose_stamped(&[0, 2, 0, 0])
            .unwrap_err()
            .contains("encapsulation"));
        let e = decode_pose_stamped(&[0, 1, 0, 0, 1, 0, 0, 0]).unwrap_err();
        assert!(e.contains("header.stamp.nanosec"), "{e}");
    }

    /// Big-endian classic CDR, encoded by hand: every value in network order, doubles aligned
    /// to 8 from the first byte after the encapsulation header.
    #[test]
    fn big_endian_cdr_decodes() {
        let mut m = vec![0u8, 0, 0, 0];
        m.extend_from_slice(&7i32.to_be_bytes());
        m.extend_from_slice(&250u32.to_be_bytes());
        m.extend_from_slice(&3u32.to_be_bytes());
        m.extend_from_slice(b"ab\0");
        m.push(0); // 15 bytes of body so far: pad to 16
        for v in [0.5, -0.25, 0.125, 0.0, 0.0, 0.6, 0.8] {
            m.extend_from_slice(&f64::to_be_bytes(v));
        }
        let p = decode_pose_stamped(&m).expect("decodes");
        assert_eq!(p.stamp_ns, 7_000_000_250);
        assert_eq!(p.frame_id, "ab");
        assert_eq!(p.position, [0.5, -0.25, 0.125]);
        assert_eq!(p.orientation_xyzw, [0.0, 0.0, 0.6, 0.8]);
    }
}
