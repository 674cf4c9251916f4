//! MP4 + depth folder input: the bundled photographs encoded losslessly by Debian's ffmpeg into
//! a 10-frame video, decoded back frame for frame (none lost at the end), tracked as the frame
//! folder of the same frames is; and truncated or short videos.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use mimic_learn::io::read_recording;
use mimic_track::image::read_rgb;
use mimic_track::input::{self, BagTopics, Ffmpeg, FrameFolder, FrameSource, Mp4Take};

const FRAMES: usize = 10;

/// Frame i of the take: handSrc for the first four, handDst after (so the tail differs from
/// the head, and a lost or repeated frame shows).
fn photo(i: usize) -> PathBuf {
    common::photo(if i < 4 { "handSrc.jpg" } else { "handDst.jpg" })
}

/// Lossless H.264 in RGB (libx264rgb, qp 0): decoding gives the pixels back.
const LOSSLESS: &[&str] = &["-c:v", "libx264rgb", "-qp", "0", "-pix_fmt", "rgb24"];
/// What cameras and phones write: lossy H.264 in 4:2:0 YUV.
const YUV420: &[&str] = &["-c:v", "libx264", "-crf", "18", "-pix_fmt", "yuv420p"];

/// Writes the frame folder `dir/folder` and the lossless MP4 take `dir/mp4` of the same frames.
fn takes(dir: &Path, frames: usize) -> (PathBuf, PathBuf) {
    takes_encoded(dir, frames, LOSSLESS)
}

fn takes_encoded(dir: &Path, frames: usize, codec: &[&str]) -> (PathBuf, PathBuf) {
    let folder = dir.join("folder");
    let photos: Vec<PathBuf> = (0..frames).map(photo).collect();
    common::frame_folder(&folder, &photos, 500, 0.02);
    let mp4 = dir.join("mp4");
    std::fs::create_dir_all(&mp4).unwrap();
    std::fs::copy(folder.join("rgbd.json"), mp4.join("rgbd.json")).unwrap();
    copy_dir(&folder.join("depth"), &mp4.join("depth"));
    let raw: Vec<u8> = photos
        .iter()
        .flat_map(|p| read_rgb(p).unwrap().data)
        .collect();
    let raw_path = dir.join("frames.rgb");
    std::fs::write(&raw_path, raw).unwrap();
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
        .args(["-s", "640x480", "-r", "30", "-i"])
        .arg(&raw_path)
        .args(codec)
        .arg(mp4.join("colour.mp4"))
        .status()
        .expect("ffmpeg (Debian's ffmpeg package) runs");
    assert!(status.success());
    (folder, mp4)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, to.join(path.file_name().unwrap())).unwrap();
    }
}

#[test]
fn every_frame_of_an_mp4_decodes_and_tracks_as_the_frame_folder_does() {
    let tmp = tempfile::tempdir().unwrap();
    let (folder_dir, mp4_dir) = takes(tmp.path(), FRAMES);
    let mp4 = Mp4Take::open(&mp4_dir, &Ffmpeg::default()).unwrap();
    let folder = FrameFolder::open(&folder_dir).unwrap();
    assert_eq!(mp4.len(), FRAMES);
    let decoded: Vec<_> = mp4.frames().map(|f| f.unwrap()).collect();
    assert_eq!(decoded.len(), FRAMES, "frames lost or added in decoding");
    for (i, (m, f)) in decoded.iter().zip(folder.frames()).enumerate() {
        let f = f.unwrap();
        assert!(m.colour == f.colour, "frame {i}: the decoded pixels differ");
        assert!(m.depth.data == f.depth.data);
        assert!((m.t - f.t).abs() < 1e-12);
    }
    // The kind is chosen by the path's form.
    let opened = input::open(&mp4_dir, &BagTopics::default()).unwrap();
    assert_eq!(opened.len(), FRAMES);
    assert_eq!(opened.path(), mp4_dir.as_path());

    let (out_mp4, out_folder) = (tmp.path().join("rec_mp4"), tmp.path().join("rec_folder"));
    let s = common::track(&mp4, &out_mp4);
    common::track(&folder, &out_folder);
    assert_eq!((s.frames, s.frames_with_hand), (FRAMES, FRAMES));
    let (a, b) = (
        read_recording(&out_mp4).unwrap(),
        read_recording(&out_folder).unwrap(),
    );
    assert_eq!(a.frames.len(), FRAMES);
    let mut worst = 0.0f64;
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        for (p, q) in fa.image.unwrap().iter().zip(fb.image.unwrap().iter()) {
            worst = worst.max((*p - *q).length());
        }
    }
    println!("largest landmark difference MP4 vs folder: {worst:.3e} depth px");
    assert!(worst < 0.05, "landmarks differ by {worst} px");
}

#[test]
fn a_lossy_yuv420_mp4_decodes_every_frame_and_tracks_close_to_the_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let (folder_dir, mp4_dir) = takes_encoded(tmp.path(), FRAMES, YUV420);
    let mp4 = Mp4Take::open(&mp4_dir, &Ffmpeg::default()).unwrap();
    let folder = FrameFolder::open(&folder_dir).unwrap();
    let decoded: Vec<_> = mp4.frames().map(|f| f.unwrap()).collect();
    assert_eq!(decoded.len(), FRAMES, "frames lost or added in decoding");
    // Colour survives the YUV round trip (the right matrix and range): a few levels on average.
    for (i, (m, f)) in decoded.iter().zip(folder.frames()).enumerate() {
        let f = f.unwrap();
        let mean = m
            .colour
            .data
            .iter()
            .zip(&f.colour.data)
            .map(|(a, b)| (*a as f64 - *b as f64).abs())
            .sum::<f64>()
            / m.colour.data.len() as f64;
        assert!(
            mean < 4.0,
            "frame {i}: mean colour difference {mean:.2} levels"
        );
    }
    let (out_mp4, out_folder) = (tmp.path().join("rec_mp4"), tmp.path().join("rec_folder"));
    common::track(&mp4, &out_mp4);
    common::track(&folder, &out_folder);
    let (a, b) = (
        read_recording(&out_mp4).unwrap(),
        read_recording(&out_folder).unwrap(),
    );
    let errors: Vec<f64> = a
        .frames
        .iter()
        .zip(&b.frames)
        .flat_map(|(fa, fb)| {
            let (pa, pb) = (fa.image.unwrap(), fb.image.unwrap());
            (0..pa.len()).map(move |k| (pa[k] - pb[k]).length())
        })
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let worst = errors.iter().copied().fold(0.0, f64::max);
    println!(
        "landmarks of the yuv420p MP4 vs the folder: mean {mean:.3}, largest {worst:.3} depth px"
    );
    // The depth image is half the colour resolution: 1 depth px is 2 colour px.
    assert!(
        mean < 1.0 && worst < 4.0,
        "mean {mean} px, largest {worst} px"
    );
}

#[test]
fn an_mp4_with_one_frame_fewer_than_the_depth_folder_is_a_count_mismatch() {
    let tmp = tempfile::tempdir().unwrap();
    let (folder_dir, mp4_dir) = takes(tmp.path(), FRAMES);
    // One more depth frame than video frames.
    std::fs::copy(
        folder_dir.join("depth/000000.png"),
        mp4_dir.join(format!("depth/{FRAMES:06}.png")),
    )
    .unwrap();
    let err = Mp4Take::open(&mp4_dir, &Ffmpeg::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!(
            "{FRAMES} colour frames but {} depth frames",
            FRAMES + 1
        )) && err.contains(&format!("frame {FRAMES} has no colour frame")),
        "{err}"
    );
}

#[test]
fn a_truncated_mp4_is_an_error_naming_the_video() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, mp4_dir) = takes(tmp.path(), FRAMES);
    let video = mp4_dir.join("colour.mp4");
    let bytes = std::fs::read(&video).unwrap();
    std::fs::write(&video, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let err = Mp4Take::open(&mp4_dir, &Ffmpeg::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("colour.mp4") && err.contains("cannot be read"),
        "{err}"
    );
}

#[test]
fn a_video_whose_tail_is_cut_is_a_count_mismatch_naming_the_first_lost_frame() {
    // moov first (faststart), then the last frames' data cut: ffprobe reads the packets that
    // are there, so the take is refused before anything is tracked.
    let tmp = tempfile::tempdir().unwrap();
    let (_, mp4_dir) = takes(tmp.path(), FRAMES);
    let video = mp4_dir.join("colour.mp4");
    let fast = mp4_dir.join("fast.mp4");
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(&video)
        .args(["-c", "copy", "-movflags", "+faststart"])
        .arg(&fast)
        .status()
        .unwrap();
    assert!(status.success());
    let bytes = std::fs::read(&fast).unwrap();
    std::fs::write(&video, &bytes[..bytes.len() * 3 / 4]).unwrap();
    std::fs::remove_file(&fast).unwrap();
    let err = input::open(&mp4_dir, &BagTopics::default())
        .err()
        .expect("a cut video must not open as a whole take")
        .to_string();
    let kept = (0..FRAMES).find(|k| {
        err.contains(&format!(
            "{k} colour frames but {FRAMES} depth frames: frame {k} has no colour frame"
        ))
    });
    assert!(kept.is_some() && err.contains("mp4"), "{err}");
}

#[test]
fn a_missing_ffmpeg_names_the_package_to_install() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, mp4_dir) = takes(tmp.path(), 2);
    let tools = Ffmpeg {
        ffmpeg: tmp.path().join("no-ffmpeg"),
        ffprobe: tmp.path().join("no-ffprobe"),
    };
    let err = Mp4Take::open(&mp4_dir, &tools).unwrap_err().to_string();
    assert!(
        err.contains("no-ffprobe")
            && err.contains("not found")
            && err.contains("apt-get install ffmpeg"),
        "{err}"
    );
}

#[test]
fn the_input_kind_is_chosen_by_the_form_of_the_path() {
    let tmp = tempfile::tempdir().unwrap();
    let (folder_dir, _) = takes(tmp.path(), 2);
    let opened = input::open(&folder_dir, &BagTopics::default()).unwrap();
    assert_eq!(opened.len(), 2);
    let err = input::open(tmp.path(), &BagTopics::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("is not an input") && err.contains(".bag") && err.contains("colour.mp4"),
        "{err}"
    );
    let not_a_bag = tmp.path().join("x.bag");
    std::fs::write(&not_a_bag, b"hello").unwrap();
    let err = input::open(&not_a_bag, &BagTopics::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("x.bag") && err.contains("not a ROS1 bag"),
        "{err}"
    );
}
