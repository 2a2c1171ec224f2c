//! Where a run's model starts: built from the config's seed, the head's mean parameters
//! from the training subset ([`crate::evaluate::mean_params`]), the read-outs near zero,
//! the backbone from [`TrainConfig::backbone_init`], and the variables that do not train
//! frozen; plus the tensor copying the resume state reuses.
use std::path::PathBuf;

use tch::{Device, Tensor};

use super::keypoint_head::KeypointHead;
use super::shipped::BackboneInit;
use super::subset::TrainData;
use super::{Objective, Result, TrainConfig, TrainError};
use crate::model::Hamer;

/// The model of a fresh run (and, for the keypoint objective, its heatmap head), built in
/// a fixed order from libtorch's generator seeded by the config's seed, so a run's start
/// does not depend on what the process did before.
pub(super) fn starting_model(cfg: &TrainConfig, mano: &mano::ManoModel, data: &TrainData, device: Device) -> Result<(Hamer, Option<KeypointHead>)> {
    tch::manual_seed(cfg.seed as i64);
    let model = if cfg.objective.adversarial() { Hamer::with_discriminator(&cfg.model, mano, device)? } else { Hamer::new(&cfg.model, mano, device)? };
    let (pose, shape, cam) = crate::evaluate::mean_params(mano, &data.samples, data.subset.indices(), cfg.rescale_factor);
    model.head().set_mean_params(&pose, &shape, &cam)?;
    // Start the read-outs near zero so the first predictions are the mean parameters, as
    // HaMeR's `INIT_DECODER_XAVIER` option does (xavier-uniform weights with gain 0.01): with
    // PyTorch's default init the camera's (tx, ty) deltas move the projected hand by several
    // crop widths at the start (the image offset is s * tx / 2) and the 2D term dominates.
    init_readouts_near_zero(&model);
    if let Some(init) = &cfg.backbone_init {
        load_backbone(&model, init)?;
    }
    let keypoints_only = matches!(cfg.objective, Objective::Keypoints2d {});
    let keypoint_head = keypoints_only.then(|| KeypointHead::new(&model));
    // The mean-parameter buffers are constants, not parameters; a keypoint run trains
    // the backbone and its heatmap head only.
    for (name, mut t) in model.var_store().variables() {
        let frozen_backbone = cfg.schedule.backbone_lr_ratio == 0.0 && is_backbone(&name);
        if name.starts_with("mano_head.init_") || (keypoints_only && name.starts_with("mano_head.")) || frozen_backbone {
            let _ = t.requires_grad_(false);
        }
    }
    Ok((model, keypoint_head))
}

/// The backbone's parameters (the group `Schedule::backbone_lr_ratio` scales).
pub(super) fn is_backbone(name: &str) -> bool {
    name.starts_with("backbone.")
}

/// Copies the `backbone.*` tensors of `init` into `model`, strictly as PyTorch's
/// `load_state_dict` (how HaMeR loads ViTPose): every backbone variable must be in the file
/// with its shape, and every `backbone.*` tensor of the file must be a backbone variable
/// (other keys, such as a keypoint run's head, are not the backbone's and are ignored).
///
/// # Errors
/// [`TrainError::Checkpoint`] naming the first missing, misshapen or unexpected tensor;
/// [`TrainError::Io`] / [`TrainError::UnknownShipped`] as [`BackboneInit::bytes`].
pub fn load_backbone(model: &Hamer, init: &BackboneInit) -> Result<()> {
    let err = |message: String| TrainError::Checkpoint { path: PathBuf::from(init.to_string()), message: format!("backbone_init: {message}") };
    let bytes = init.bytes()?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| err(e.to_string()))?;
    let variables = model.var_store().variables();
    let mut unexpected: Vec<String> = st.names().into_iter().filter(|n| is_backbone(n) && !variables.contains_key(*n)).map(|n| n.to_string()).collect();
    if !unexpected.is_empty() {
        unexpected.sort();
        return Err(err(format!("{} tensors are not variables of the model's backbone, e.g. {}", unexpected.len(), unexpected[0])));
    }
    tch::no_grad(|| copy_variables(model, is_backbone, |name| read_tensor(&st, name).map_err(err), err))
}

/// A tensor of a safetensors file as an f32 / i64 tensor on the CPU.
pub(super) fn read_tensor(st: &safetensors::SafeTensors<'_>, name: &str) -> std::result::Result<Tensor, String> {
    let view = st.tensor(name).map_err(|e| format!("{name}: {e}"))?;
    let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
    Ok(match view.dtype() {
        safetensors::Dtype::F32 => Tensor::from_slice(&view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect::<Vec<_>>()).view(shape.as_slice()),
        safetensors::Dtype::I64 => Tensor::from_slice(&view.data().chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes"))).collect::<Vec<_>>()).view(shape.as_slice()),
        other => return Err(format!("{name}: unexpected dtype {other:?}")),
    })
}

/// Copies `get(name)` into every variable of `model` whose name passes `select`
/// (call under `no_grad`); a shape that differs from the variable's is an error.
pub(super) fn copy_variables(model: &Hamer, select: impl Fn(&str) -> bool, get: impl Fn(&str) -> Result<Tensor>, err: impl Fn(String) -> TrainError) -> Result<()> {
    let device = model.device();
    for (name, var) in model.var_store().variables() {
        if !select(&name) {
            continue;
        }
        let src = get(&name)?;
        if src.size() != var.size() {
            return Err(err(format!("{name}: shape {:?}, the model has {:?}", src.size(), var.size())));
        }
        let mut v = var.shallow_clone();
        v.copy_(&src.to_device(device));
    }
    Ok(())
}

/// Xavier-uniform weights with gain 0.01 and zero biases for the head's pose, shape and
/// camera read-outs (`decpose`, `decshape`, `deccam`).
fn init_readouts_near_zero(model: &Hamer) {
    // Sorted, so the random draws do not depend on the var store's hash order.
    let mut vars: Vec<(String, Tensor)> = model.var_store().variables().into_iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    tch::no_grad(|| {
        for (name, t) in vars {
            let Some(layer) = crate::evaluate::READOUTS.iter().find(|p| name.starts_with(**p)) else { continue };
            let mut t = t.shallow_clone();
            if name == format!("{layer}weight") {
                let size = t.size();
                let (fan_out, fan_in) = (size[0] as f64, size[1] as f64);
                let bound = 0.01 * (6.0 / (fan_in + fan_out)).sqrt();
                let _ = t.uniform_(-bound, bound);
            } else {
                let _ = t.zero_();
            }
        }
    });
}
