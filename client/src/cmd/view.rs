//! `mimic view`: a live window of a running daemon's scene, rendered offscreen by MuJoCo from
//! the joint positions of its telemetry and shown in an X11 window. A separate process that
//! only subscribes to telemetry, so the real-time loop does not notice it.

use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_sim::render::{Quality, RenderSettings, Renderer};
use x11rb::connection::{Connection, RequestConnection as _};
use x11rb::protocol::xproto::{
    AtomEnum, ConnectionExt as _, CreateGCAux, CreateWindowAux, EventMask, ImageFormat, ImageOrder,
    PropMode, WindowClass,
};
use x11rb::protocol::Event;
use x11rb::wrapper::ConnectionExt as _;

use crate::cmd::control::{print_json, target, to_exit, CONNECT_TIMEOUT};
use crate::cmd::demo::common::video::parse_size;
use crate::cmd::render::parse_view;
use crate::exit::{self, Exit};
use crate::ipc::{DaemonClient, Ports};
use crate::video::replay::Stage;
use crate::video::State;
use crate::Global;

/// `mimic view`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Show a running mimicd's scene live in a window: the arm, the gripper and the \
tracked object from the daemon's telemetry, rendered offscreen by MuJoCo (EGL) and drawn into an \
X11 window (DISPLAY; under no desktop, e.g. `xvfb-run mimic view`). It only subscribes to \
telemetry, like `mimic watch`: the daemon's control loop is not affected. Close the window or \
press Ctrl-C to stop.",
    after_help = "Examples:\n  mimic view\n  mimic view --scene place --size 1280x720\n  mimic view --seconds 10 --json"
)]
pub struct ViewArgs {
    /// The scene the daemon runs (`mimicd --scene`): `digits`, `place` or an MJCF file.
    #[arg(long, default_value = mimic_daemon::config::DEFAULT_SCENE)]
    pub scene: String,
    /// Window size, WIDTHxHEIGHT.
    #[arg(long, default_value = "960x540", value_parser = parse_size, value_name = "WxH")]
    pub size: (u32, u32),
    /// Frames per second to draw at most.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Close after this many seconds (default: when the window is closed).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Camera: lookat x,y,z, distance, azimuth, elevation (m, m, degrees).
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,Z,DIST,AZ,EL")]
    pub view: Option<String>,
}

fn usage(msg: impl Into<String>) -> anyhow::Error {
    Exit::new(exit::UNAVAILABLE, msg).into()
}

/// Runs `mimic view`.
pub fn run(a: &ViewArgs, global: &Global) -> anyhow::Result<()> {
    let (w, h) = a.size;
    if !(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 240.0) {
        return Err(usage(format!("--fps {}: give 0 < fps <= 240", a.fps)));
    }
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            return Err(usage(format!("--seconds {s}: give a positive number")));
        }
    }
    let view = parse_view(a.view.as_deref())?;
    let client = DaemonClient::connect_to(&target(global)?, Ports::TELEMETRY, CONNECT_TIMEOUT)
        .map_err(to_exit)?;
    let stream = client
        .subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)
        .map_err(to_exit)?;
    let mut stage = Stage::load(&a.scene)?;
    let mut renderer = Renderer::new(
        &stage.m,
        RenderSettings {
            width: w,
            height: h,
            quality: Quality::Fast,
            depth: false,
        },
    )
    .map_err(|e| usage(format!("--size {w}x{h}: {e}")))?;
    renderer.set_view(view);

    let (conn, screen_num) = x11rb::connect(None).map_err(|e| {
        usage(format!(
            "no X display to open the window on ({e}; DISPLAY={:?}): run it in a desktop \
             session, or headless under Xvfb (`xvfb-run mimic view`)",
            std::env::var("DISPLAY").unwrap_or_default()
        ))
    })?;
    let screen = &conn.setup().roots[screen_num];
    let format = conn
        .setup()
        .pixmap_formats
        .iter()
        .find(|f| f.depth == screen.root_depth)
        .copied();
    if screen.root_depth != 24
        || format.map(|f| f.bits_per_pixel) != Some(32)
        || conn.setup().image_byte_order != ImageOrder::LSB_FIRST
    {
        anyhow::bail!(
            "the X screen has depth {} ({:?} bits per pixel): mimic view draws 24-bit colour in 32-bit pixels",
            screen.root_depth,
            format.map(|f| f.bits_per_pixel)
        );
    }
    let win = conn.generate_id()?;
    conn.create_window(
        screen.root_depth,
        win,
        screen.root,
        0,
        0,
        w as u16,
        h as u16,
        0,
        WindowClass::INPUT_OUTPUT,
        screen.root_visual,
        &CreateWindowAux::new()
            .background_pixel(screen.black_pixel)
            .event_mask(EventMask::EXPOSURE | EventMask::STRUCTURE_NOTIFY),
    )?;
    let title = format!("mimic view — {}", global.instance);
    conn.change_property8(
        PropMode::REPLACE,
        win,
        AtomEnum::WM_NAME,
        AtomEnum::STRING,
        title.as_bytes(),
    )?;
    let wm_protocols = conn.intern_atom(false, b"WM_PROTOCOLS")?.reply()?.atom;
    let wm_delete = conn.intern_atom(false, b"WM_DELETE_WINDOW")?.reply()?.atom;
    conn.change_property32(
        PropMode::REPLACE,
        win,
        wm_protocols,
        AtomEnum::ATOM,
        &[wm_delete],
    )?;
    conn.map_window(win)?;
    let gc = conn.generate_id()?;
    conn.create_gc(gc, win, &CreateGCAux::new())?;
    conn.flush()?;

    // Rows per PutImage request, within the server's request size.
    let row_bytes = 4 * w as usize;
    let max_rows = ((conn.maximum_request_bytes().saturating_sub(64)) / row_bytes).max(1);
    let period = Duration::from_secs_f64(1.0 / a.fps);
    let started = Instant::now();
    let end = a.seconds.map(|s| started + Duration::from_secs_f64(s));
    let mut bgrx = vec![0u8; row_bytes * h as usize];
    let (mut frames, mut last_tick) = (0u64, None::<u64>);
    'frames: loop {
        let frame_start = Instant::now();
        while let Some(ev) = conn.poll_for_event()? {
            match ev {
                Event::ClientMessage(m) if m.data.as_data32()[0] == wm_delete => break 'frames,
                Event::DestroyNotify(_) => break 'frames,
                _ => {}
            }
        }
        let t = stream.latest().map_err(to_exit)?;
        last_tick = Some(t.tick);
        stage.show(&State {
            t: t.sim_time,
            q: t.q,
            gripper_width_m: t.gripper_width_m,
            object: Some(t.object_pos),
            tcp: [t.tcp_actual[0], t.tcp_actual[1], t.tcp_actual[2]],
            target: None,
            phase: None,
        });
        let caption = format!(
            "{}  t = {:.2} s  {}",
            global.instance,
            t.sim_time,
            mimic_shm_schema::ExecState::name_of(t.state)
        );
        renderer
            .render(&stage.m, &mut stage.d, &[], Some(&caption))
            .context("rendering the scene")?;
        for (px, rgb) in bgrx.chunks_exact_mut(4).zip(renderer.rgb().chunks_exact(3)) {
            px[0] = rgb[2];
            px[1] = rgb[1];
            px[2] = rgb[0];
            px[3] = 0;
        }
        for (band, rows) in bgrx.chunks(max_rows * row_bytes).enumerate() {
            let y = band * max_rows;
            conn.put_image(
                ImageFormat::Z_PIXMAP,
                win,
                gc,
                w as u16,
                (rows.len() / row_bytes) as u16,
                0,
                y as i16,
                0,
                screen.root_depth,
                rows,
            )?;
        }
        conn.flush()?;
        frames += 1;
        if end.is_some_and(|e| Instant::now() >= e) {
            break;
        }
        if let Some(rest) = period.checked_sub(frame_start.elapsed()) {
            std::thread::sleep(rest);
        }
    }
    let secs = started.elapsed().as_secs_f64();
    if global.json {
        print_json(&serde_json::json!({
            "frames": frames, "seconds": secs, "frames_per_s": frames as f64 / secs,
            "width": w, "height": h, "last_tick": last_tick,
        }));
    } else {
        println!(
            "showed {frames} frames in {secs:.1} s ({:.1} frames/s)",
            frames as f64 / secs
        );
    }
    Ok(())
}
