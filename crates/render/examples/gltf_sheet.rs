//! Renders a glTF hand from the file alone beside the `pose` example's mesh: the picture of the
//! glTF export in the README.
//!
//! The `.glb` (written by `mano`'s `gltf` example) is evaluated by `gltf-eval`, which implements
//! the glTF 2.0 specification's node hierarchy, animation sampling, morph targets and skinning;
//! the other column is the `pose` example's output for the same parameter file (MANO's forward
//! pass). Each row is one keyframe, rendered from the front and the side.
//!
//! ```text
//! cargo run --release -p mano --example gltf -- --model builtin --params docs/figures/gltf_params.json --out /tmp/hand.glb
//! cargo run --release -p mano --example pose -- --model builtin --params docs/figures/gltf_params.json --out /tmp/pose.json
//! cargo run --release -p render --example gltf_sheet -- --glb /tmp/hand.glb --pose /tmp/pose.json --model builtin --out docs/figures/gltf_hand.png
//! ```

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Parser;
use render::glam::Vec3;
use render::{render_views, Background, Camera, Material, Mesh, RenderSettings, Sheet, View};

/// Render a glTF hand, evaluated from the file, beside the pose example's mesh.
#[derive(Parser, Debug)]
struct Args {
    /// The `.glb` file (the `gltf` example's output).
    #[arg(long)]
    glb: PathBuf,
    /// The `pose` example's output for the same parameters.
    #[arg(long)]
    pose: PathBuf,
    /// The model both were made with (`builtin` or a model file): the pose mesh's triangles.
    #[arg(long, default_value = "builtin")]
    model: String,
    /// The model is a left hand.
    #[arg(long)]
    left: bool,
    /// Output picture (.png or .jpg).
    #[arg(long)]
    out: PathBuf,
    /// Size of each view in pixels (square).
    #[arg(long, default_value_t = 224)]
    size: u32,
    /// Samples per pixel.
    #[arg(long, default_value_t = 16)]
    spp: u32,
}

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let doc = gltf_eval::Document::from_path(&args.glb).with_context(|| format!("reading {}", args.glb.display()))?;
    if doc.animation_count() == 0 {
        bail!("{}: no animation", args.glb.display());
    }
    let times = doc.keyframe_times(0)?;
    let text = std::fs::read_to_string(&args.pose).with_context(|| format!("reading {}", args.pose.display()))?;
    let pose: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{}: invalid JSON", args.pose.display()))?;
    let entries = pose.as_array().with_context(|| format!("{}: expected the pose example's array", args.pose.display()))?;
    if entries.len() != times.len() {
        bail!("{} has {} entries but {} has {} keyframes", args.pose.display(), entries.len(), args.glb.display(), times.len());
    }
    let model = mano::ManoModel::from_arg(&args.model, args.left)?;
    // A file written in camera axes is turned back (glTF +Y up to y down) to compare.
    let camera_axes = doc.json().scenes.first().and_then(|s| s.extras.as_ref()).is_some_and(|e| e.get().contains(r#""axes":"camera""#));

    let camera = Camera::new(args.size, args.size, 2.1 * args.size as f32, 2.1 * args.size as f32, args.size as f32 / 2.0, args.size as f32 / 2.0)?;
    let settings = RenderSettings { spp: args.spp, ..RenderSettings::figure() };
    let views = [View::Front, View::Side];
    let mut sheet = Sheet::new(times.len(), 4)?
        .title("glTF export: the file evaluated by the glTF specification beside MANO's forward pass")
        .column_headers(["pose example, front", "pose example, side", "glTF file, front", "glTF file, side"])
        .row_labels(times.iter().enumerate().map(|(k, t)| format!("keyframe {k} ({t:.3} s)")))
        .font_size(15.0);
    let mut worst = 0.0f64;
    for (row, (t, entry)) in times.iter().zip(entries).enumerate() {
        let pose_vertices: Vec<[f64; 3]> = entry["vertices"]
            .as_array()
            .with_context(|| format!("{}[{row}]: no vertices", args.pose.display()))?
            .iter()
            .map(|p| [0, 1, 2].map(|k| p[k].as_f64().unwrap_or(f64::NAN)))
            .collect();
        let evaluated = doc.evaluate(Some((0, *t)))?;
        let prim = evaluated.primitives.first().with_context(|| format!("{}: no mesh", args.glb.display()))?;
        let gltf_vertices: Vec<[f64; 3]> =
            prim.positions.iter().map(|p| if camera_axes { [p[0], -p[1], -p[2]] } else { *p }).collect();
        if gltf_vertices.len() != pose_vertices.len() {
            bail!("the glTF mesh has {} vertices, the pose mesh {}", gltf_vertices.len(), pose_vertices.len());
        }
        for (a, b) in gltf_vertices.iter().zip(&pose_vertices) {
            worst = worst.max((0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max));
        }
        // Both meshes are placed with the pose mesh's centroid 0.5 m in front of the camera.
        let centroid = pose_vertices.iter().fold([0.0; 3], |c, p| [c[0] + p[0], c[1] + p[1], c[2] + p[2]]).map(|x| x / pose_vertices.len() as f64);
        let place = |v: &[[f64; 3]]| -> Vec<[f32; 3]> {
            v.iter().map(|p| (Vec3::new((p[0] - centroid[0]) as f32, (p[1] - centroid[1]) as f32, (p[2] - centroid[2]) as f32 + 0.5)).to_array()).collect()
        };
        let meshes = [
            Mesh::new(format!("pose mesh {row}"), place(&pose_vertices), model.faces.clone())?,
            Mesh::new(format!("glTF mesh {row}"), place(&gltf_vertices), prim.triangles.clone())?,
        ];
        for (m, mesh) in meshes.iter().enumerate() {
            let frames = render_views(mesh, Material::hamer_hand(), &camera, &views, &settings)?;
            for (v, frame) in frames.iter().enumerate() {
                sheet.set(row, 2 * m + v, frame.composite(&Background::Color([255; 3]))?)?;
            }
        }
    }
    sheet.save(&args.out).with_context(|| format!("saving {}", args.out.display()))?;
    println!("wrote {} ({} keyframes; largest vertex difference {worst:.2e} m)", args.out.display(), times.len());
    Ok(())
}
