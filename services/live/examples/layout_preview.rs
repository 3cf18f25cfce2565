//! A picture of what config/foxglove-layout.json's panels show, drawn from the live viewer's own
//! messages for one frame of the bundled gesture: the image panel (the /camera/image JPEG as the
//! viewer scales it, with the /pose/annotations and /hands/annotations point lists drawn over it)
//! above the 3D panels' content (person and NICO, as `mimic render` draws them).
//!
//! `cargo run -p mimic-live --example layout_preview -- [FRAME] [OUT.png]`
//! (default frame 24, docs/live-layout.png).

use anyhow::{Context, Result};
use foxglove::messages::points_annotation;
use image::{imageops, Rgb, RgbImage};
use mimic_common::config::{config_dir, repo_root};
use mimic_common::landmarks_jsonl::read_records;
use mimic_common::{FrameHeader, PixelFormat};
use mimic_live::image::scaled_frame;
use mimic_live::LiveConfig;
use mimic_motors::render::{draw_disc, draw_line, render_figure};
use mimic_nico::NicoConfig;

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let frame: u64 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(24);
    let out = args.next().unwrap_or_else(|| repo_root().join("docs/live-layout.png").display().to_string());
    let root = repo_root();
    let records = read_records(&root.join("samples/gesture/mediapipe_reference_video.jsonl"))?;
    let rec = records.iter().find(|r| r.frame == frame).with_context(|| format!("no frame {frame}"))?;
    let field = |(f, r): (String, String)| anyhow::anyhow!("{f}: {r}");
    let (pose, hands) = (rec.pose_landmarks().map_err(field)?, rec.hand_landmarks().map_err(field)?);

    // The image panel: the frame scaled as the viewer sends it, the annotations over it.
    let source = image::open(root.join("samples/gesture").join(&rec.source))?.to_rgb8();
    let (w, h) = source.dimensions();
    let header = FrameHeader {
        width: w,
        height: h,
        stride: w * 3,
        pixel_format: PixelFormat::Rgb8 as u32,
        ..Default::default()
    };
    let cfg = LiveConfig::default();
    let mut scaled = Vec::new();
    let small = scaled_frame(&header, source.as_raw(), &cfg.image, &mut scaled)?;
    let mut panel = RgbImage::from_raw(small.width, small.height, scaled).context("scaled image")?;
    let scale = small.width as f64 / w as f64;
    let annotations = mimic_recorder::views::image_annotations(Some(&pose), Some(&hands));
    for ann in &annotations.points {
        let c = ann.outline_color.unwrap_or_default();
        let color = Rgb([(c.r * 255.0) as u8, (c.g * 255.0) as u8, (c.b * 255.0) as u8]);
        let p = |i: usize| (ann.points[i].x * scale, ann.points[i].y * scale);
        if ann.r#type == points_annotation::Type::LineList as i32 {
            for k in (0..ann.points.len() / 2).map(|k| 2 * k) {
                draw_line(&mut panel, p(k), p(k + 1), ann.thickness * 0.75, color);
            }
        } else {
            (0..ann.points.len()).for_each(|i| draw_disc(&mut panel, p(i), ann.thickness * 0.5, color));
        }
    }

    // The 3D panels' content: the person and NICO at the goals for this frame.
    let nico = NicoConfig::load(&config_dir().join("nico.toml"))?;
    let angles = mimic_reconstruct::reconstruct(&pose, Some(&hands), &Default::default());
    let goals = mimic_reconstruct::GoalMapper::new(&nico)?.map(&angles);
    let joints = nico.by_index();
    let robot: [f64; 12] = std::array::from_fn(|i| joints[i].clamp_to_limits(goals.goals[i].goal_deg as f64));
    let figure = render_figure(Some(&pose), Some(&hands), &robot);
    let figure =
        imageops::resize(&figure, figure.width() * 2 / 3, figure.height() * 2 / 3, imageops::FilterType::Triangle);

    let width = panel.width().max(figure.width());
    let mut sheet = RgbImage::from_pixel(width, panel.height() + figure.height(), Rgb([24, 24, 28]));
    imageops::replace(&mut sheet, &panel, ((width - panel.width()) / 2) as i64, 0);
    imageops::replace(&mut sheet, &figure, 0, panel.height() as i64);
    sheet.save(&out).with_context(|| format!("writing {out}"))?;
    println!("wrote {out} ({}x{})", sheet.width(), sheet.height());
    Ok(())
}
