//! `hamer inspect-data`: what a dataset reader yields, written as one safetensors file.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use data::hamer_eval::EvalFile;
use data::hamer_tars::{FilterConfig, TarItem, TarReader};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

/// Write what a dataset reader yields, in reading order, with no shuffle and no
/// augmentation: per hand `<i>.img` (3x256x256, normalised RGB), `<i>.mask` (256x256,
/// training shards only), `<i>.keypoints_2d` (21x3, crop-normalised), `<i>.keypoints_3d`
/// (21x4), `<i>.box_center`, `<i>.box_size`, `<i>.mano.{global_orient,hand_pose,betas}` and
/// `<i>.has_mano.{global_orient,hand_pose,betas}`; the metadata holds each hand's sample
/// key, the filters' counts and the skipped samples with why.
///
/// Datasets: `hamer-tars:PATTERN[;PATTERN...]` reads HaMeR's webdataset shards (brace
/// patterns such as `dataset_tars/freihand-train/{000000..000130}.tar`) through HaMeR's
/// `low1` filters + `BETAS_REG`; `hamer-npz:FILE,IMAGES` reads an evaluation file
/// (`hamer_evaluation_data/*.npz`) with its image folder, cropped with `--rescale-factor`.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer inspect-data --dataset 'hamer-tars:dataset_tars/freihand-train/{000000..000003}.tar' --limit 64 --out freihand.safetensors\n  hamer inspect-data --dataset hamer-npz:hamer_evaluation_data/freihand_val.npz,FreiHAND/evaluation/rgb --rescale-factor -1 --out val.safetensors"
)]
pub struct InspectDataArgs {
    /// `hamer-tars:PATTERN[;PATTERN...]` or `hamer-npz:FILE,IMAGES`.
    #[arg(long)]
    dataset: String,
    /// Box rescale factor of an evaluation file: 2 for the HInt subsets, -1 for the
    /// 192:256-expanded box of FreiHAND and HO3D.
    #[arg(long, default_value_t = 2.0, allow_hyphen_values = true)]
    rescale_factor: f32,
    /// At most this many hands.
    #[arg(long)]
    limit: Option<usize>,
    /// The safetensors file to write.
    #[arg(long)]
    out: PathBuf,
}

/// One output tensor: name, shape, little-endian f32 bytes.
type Named = (String, Vec<usize>, Vec<u8>);

fn push(out: &mut Vec<Named>, i: usize, name: &str, shape: &[usize], values: &[f32]) {
    out.push((format!("{i}.{name}"), shape.to_vec(), values.iter().flat_map(|v| v.to_le_bytes()).collect()));
}

fn tensors_of(i: usize, item: &TarItem, with_mask: bool, out: &mut Vec<Named>) {
    push(out, i, "img", &[3, 256, 256], &item.img);
    if with_mask {
        push(out, i, "mask", &[256, 256], &item.mask);
    }
    push(out, i, "keypoints_2d", &[21, 3], &item.keypoints_2d.concat());
    push(out, i, "keypoints_3d", &[21, 4], &item.keypoints_3d.concat());
    push(out, i, "box_center", &[2], &item.box_center);
    push(out, i, "box_size", &[1], &[item.box_size]);
    push(out, i, "mano.global_orient", &[3], &item.global_orient);
    push(out, i, "mano.hand_pose", &[45], &item.hand_pose);
    push(out, i, "mano.betas", &[10], &item.betas);
    for (k, name) in ["global_orient", "hand_pose", "betas"].iter().enumerate() {
        push(out, i, &format!("has_mano.{name}"), &[1], &[item.has_mano[k]]);
    }
}

/// Runs `hamer inspect-data`.
pub fn run(args: InspectDataArgs) -> anyhow::Result<()> {
    let limit = args.limit.unwrap_or(usize::MAX);
    let mut tensors = Vec::new();
    let mut keys = Vec::new();
    let mut metadata = BTreeMap::new();
    if let Some(patterns) = args.dataset.strip_prefix("hamer-tars:") {
        let patterns: Vec<String> = patterns.split(';').filter(|p| !p.is_empty()).map(str::to_string).collect();
        if patterns.is_empty() {
            bail!("--dataset hamer-tars: needs at least one shard pattern");
        }
        let mut reader = TarReader::new(&patterns, FilterConfig::low1())?;
        for item in reader.by_ref() {
            let item = item?;
            tensors_of(keys.len(), &item, true, &mut tensors);
            keys.push(item.key);
            if keys.len() >= limit {
                break;
            }
        }
        for s in &reader.skips {
            eprintln!("skipped {} in {}: {}", s.key, s.shard.display(), s.reason);
        }
        let c = &reader.counts;
        eprintln!(
            "{} hands read, {} kept; filters: {} keypoint sets suppressed, {} betas suppressed, {} labels unpaired, {} dropped for few keypoints, {} for reprojection, {} given zero betas; {} samples skipped",
            c.hands_read, c.hands_kept, c.keypoints_suppressed, c.betas_suppressed, c.labels_unpaired, c.dropped_few_keypoints, c.dropped_reprojection, c.betas_zeroed, reader.skips.len()
        );
        metadata.insert("counts".to_string(), serde_json::to_string(&reader.counts)?);
        metadata.insert("skips".to_string(), serde_json::to_string(&reader.skips)?);
    } else if let Some(spec) = args.dataset.strip_prefix("hamer-npz:") {
        let Some((file, images)) = spec.split_once(',') else {
            bail!("--dataset hamer-npz:FILE,IMAGES needs the npz file and the image folder, separated by a comma");
        };
        if !(args.rescale_factor == -1.0 || args.rescale_factor.is_finite() && args.rescale_factor > 0.0) {
            bail!("--rescale-factor must be positive or -1, got {}", args.rescale_factor);
        }
        let eval = EvalFile::open(file, images)?;
        for i in 0..eval.len().min(limit) {
            let item = eval.item(i, args.rescale_factor)?;
            tensors_of(i, &item, false, &mut tensors);
            keys.push(item.key);
        }
        metadata.insert("rescale_factor".to_string(), args.rescale_factor.to_string());
        eprintln!("{} entries written", keys.len());
    } else {
        bail!("--dataset {:?}: expected hamer-tars:PATTERN or hamer-npz:FILE,IMAGES", args.dataset);
    }
    metadata.insert("keys".to_string(), serde_json::to_string(&keys)?);
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(name, shape, bytes)| Ok((name.clone(), TensorView::new(Dtype::F32, shape.clone(), bytes)?)))
        .collect::<Result<_, safetensors::SafeTensorError>>()?;
    let bytes = safetensors::serialize(views, Some(metadata.into_iter().collect())).context("serialising the tensors")?;
    outfile::write(&args.out, &bytes)?;
    eprintln!("wrote {} ({} hands)", args.out.display(), keys.len());
    Ok(())
}
