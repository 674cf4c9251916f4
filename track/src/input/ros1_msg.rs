//! ROS1 message deserialization (little-endian; strings and arrays prefixed by a u32 length)
//! of the few message types a bag input reads, and the decoding of their images.

use glam::{DAffine3, DQuat, DVec3};
use mimic_learn::camera::{DepthImage, Intrinsics};

use crate::image::RgbImage;

/// Little-endian reader of ROS1-serialized data.
pub(super) struct Ros1Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

/// Data ended before a field did.
#[derive(Debug)]
pub(super) struct Truncated;

impl<'a> Ros1Reader<'a> {
    pub(super) fn new(data: &'a [u8]) -> Self {
        Ros1Reader { data, pos: 0 }
    }

    pub(super) fn left(&self) -> usize {
        self.data.len() - self.pos
    }

    pub(super) fn take(&mut self, n: usize) -> Result<&'a [u8], Truncated> {
        if n > self.left() {
            return Err(Truncated);
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub(super) fn u8(&mut self) -> Result<u8, Truncated> {
        Ok(self.take(1)?[0])
    }

    pub(super) fn u32(&mut self) -> Result<u32, Truncated> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub(super) fn f32(&mut self) -> Result<f32, Truncated> {
        Ok(f32::from_bits(self.u32()?))
    }

    pub(super) fn f64(&mut self) -> Result<f64, Truncated> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }

    /// A length-prefixed byte array (`uint8[]`, `string`).
    pub(super) fn bytes(&mut self) -> Result<&'a [u8], Truncated> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    pub(super) fn string(&mut self) -> Result<String, Truncated> {
        Ok(String::from_utf8_lossy(self.bytes()?).into_owned())
    }

    /// `std_msgs/Header`: seq, stamp, frame_id; returns the stamp in ns.
    pub(super) fn header_stamp(&mut self) -> Result<i128, Truncated> {
        let _seq = self.u32()?;
        let sec = self.u32()?;
        let nsec = self.u32()?;
        let _frame_id = self.bytes()?;
        Ok(sec as i128 * 1_000_000_000 + nsec as i128)
    }
}

/// The fields of a `sensor_msgs/Image`, its pixels still in the message.
pub(super) struct ImageMsg<'a> {
    pub(super) stamp_ns: i128,
    pub(super) height: u32,
    pub(super) width: u32,
    pub(super) encoding: String,
    pub(super) big_endian: bool,
    pub(super) step: u32,
    pub(super) data: &'a [u8],
    /// Metres per depth unit, which librealsense 2.x appends to depth images it records.
    pub(super) depth_units: Option<f32>,
}

/// Reads a `sensor_msgs/Image` (its pixels stay borrowed).
pub(super) fn parse_image(msg: &[u8]) -> Result<ImageMsg<'_>, Truncated> {
    let mut r = Ros1Reader::new(msg);
    Ok(ImageMsg {
        stamp_ns: r.header_stamp()?,
        height: r.u32()?,
        width: r.u32()?,
        encoding: r.string()?,
        big_endian: r.u8()? != 0,
        step: r.u32()?,
        data: r.bytes()?,
        depth_units: if r.left() == 4 { Some(r.f32()?) } else { None },
    })
}

/// An rgb8 or bgr8 image as RGB, rows without their padding.
pub(super) fn decode_colour(img: &ImageMsg<'_>) -> RgbImage {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let mut data = Vec::with_capacity(w * h * 3);
    for v in 0..h {
        let row = &img.data[v * step..v * step + w * 3];
        if img.encoding == "bgr8" {
            data.extend(row.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]));
        } else {
            data.extend_from_slice(row);
        }
    }
    RgbImage {
        width: w,
        height: h,
        data,
    }
}

/// A 16UC1/mono16 image, in the byte order it says.
pub(super) fn decode_depth(img: &ImageMsg<'_>) -> DepthImage {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let mut depth = DepthImage::zeros(img.width, img.height);
    for v in 0..h {
        let row = &img.data[v * step..v * step + w * 2];
        for (u, px) in row.chunks_exact(2).enumerate() {
            let b = [px[0], px[1]];
            depth.data[v * w + u] = if img.big_endian {
                u16::from_be_bytes(b)
            } else {
                u16::from_le_bytes(b)
            };
        }
    }
    depth
}

/// `sensor_msgs/CameraInfo` → intrinsics (K; the distortion is not applied).
pub(super) fn parse_camera_info(msg: &[u8], depth_scale: f64) -> Result<Intrinsics, Truncated> {
    let mut r = Ros1Reader::new(msg);
    r.header_stamp()?;
    let height = r.u32()?;
    let width = r.u32()?;
    let _model = r.bytes()?;
    let n_d = r.u32()? as usize;
    r.take(n_d.checked_mul(8).ok_or(Truncated)?)?;
    let mut k = [0.0; 9];
    for v in &mut k {
        *v = r.f64()?;
    }
    // R (9), P (12), binning (2 × u32), roi (4 × u32, bool): present in a whole message.
    r.take(21 * 8 + 2 * 4 + 4 * 4 + 1)?;
    Ok(Intrinsics {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        width,
        height,
        depth_scale,
    })
}

/// `geometry_msgs/Transform` → the rigid motion it describes.
pub(super) fn parse_transform(msg: &[u8]) -> Result<DAffine3, Truncated> {
    let mut r = Ros1Reader::new(msg);
    let t = DVec3::new(r.f64()?, r.f64()?, r.f64()?);
    let (x, y, z, w) = (r.f64()?, r.f64()?, r.f64()?, r.f64()?);
    let q = DQuat::from_xyzw(x, y, z, w);
    Ok(DAffine3::from_rotation_translation(q.normalize(), t))
}
