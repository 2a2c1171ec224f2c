//! The resume state (`last.safetensors`): every model variable under its official
//! name, the optimiser's moments (`optimizer.exp_avg.<name>`,
//! `optimizer.exp_avg_sq.<name>`) and step counts (`optimizer.step`), and in the
//! metadata the format (`hamer-rs-train/1`), the step, the resolved model config, the
//! train config, the training subset and the run's [`History`].
use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::Tensor;

use super::init::{copy_variables, read_tensor};
use super::optim::AdamW;
use super::run_dir::RunDir;
use super::{Result, SubsetRecord, TrainConfig, TrainError};
use crate::checkpoint::tensor_view;
use crate::model::Hamer;

/// Loss and validation curves of the whole run, carried in the resume state so a
/// resumed run reports all of it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// `(step, loss)` of every log line.
    pub loss: Vec<(u64, f64)>,
    /// `(step, PCK@0.1)` of every validation.
    pub val: Vec<(u64, f64)>,
    /// The loss of the run's first step.
    pub first_loss: Option<f64>,
}

/// Everything a resume state holds besides the tensors.
pub(super) struct Saved<'a> {
    pub step: usize,
    pub cfg: &'a TrainConfig,
    pub subset: &'a SubsetRecord,
    pub history: &'a History,
    /// Where a streamed run's data stream is.
    pub stream: Option<&'a data::mixture::StreamPosition>,
}

/// Writes the resume state of `model` and `opt` into `run`.
pub(super) fn save(run: &RunDir, model: &Hamer, opt: &AdamW, saved: &Saved<'_>) -> Result<()> {
    let err = |message: String| TrainError::Checkpoint { path: run.last(), message };
    let mut named = Vec::new();
    for (k, t) in model.var_store().variables() {
        named.push((k.clone(), tensor_view(&k, &t).map_err(err)?));
    }
    for (i, n) in opt.names.iter().enumerate() {
        let (m, v) = (format!("optimizer.exp_avg.{n}"), format!("optimizer.exp_avg_sq.{n}"));
        named.push((m.clone(), tensor_view(&m, &opt.exp_avg[i]).map_err(err)?));
        named.push((v.clone(), tensor_view(&v, &opt.exp_avg_sq[i]).map_err(err)?));
    }
    named.push(("optimizer.step".into(), tensor_view("optimizer.step", &Tensor::from_slice(&opt.steps)).map_err(err)?));
    named.sort_by(|a, b| a.0.cmp(&b.0));
    fn json<T: Serialize + ?Sized>(v: &T, err: impl Fn(String) -> TrainError) -> Result<String> {
        serde_json::to_string(v).map_err(|e| err(e.to_string()))
    }
    let mut metadata = HashMap::from([
        ("format".to_string(), "hamer-rs-train/1".to_string()),
        ("step".to_string(), saved.step.to_string()),
        (crate::checkpoint::CONFIG_METADATA_KEY.to_string(), json(&model.config().resolved(), err)?),
        ("train_config".to_string(), json(saved.cfg, err)?),
        ("subset".to_string(), json(saved.subset, err)?),
        ("curves".to_string(), json(saved.history, err)?),
    ]);
    if let Some(p) = saved.stream {
        metadata.insert("data_stream".to_string(), json(p, err)?);
    }
    run.write_state(&named, metadata)
}

/// Reads the resume state at `path` into the model and optimiser after checking that it
/// was written by a run of `cfg` on `subset`; returns its step, history and, for a streamed
/// run, its data stream's position.
pub(super) fn load(path: &Path, model: &mut Hamer, opt: &mut AdamW, cfg: &TrainConfig, subset: &SubsetRecord) -> Result<(usize, History, Option<data::mixture::StreamPosition>)> {
    let err = |message: String| TrainError::Checkpoint { path: path.to_path_buf(), message };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| err(e.to_string()))?;
    let meta = meta.metadata().clone().unwrap_or_default();
    let field = |key: &str| meta.get(key).ok_or_else(|| err(format!("no {key} in the metadata")));
    let saved_cfg: TrainConfig = serde_json::from_str(field("train_config")?).map_err(|e| err(e.to_string()))?;
    if &saved_cfg != cfg {
        return Err(TrainError::DifferentConfig { path: path.to_path_buf() });
    }
    let saved_subset: SubsetRecord = serde_json::from_str(field("subset")?).map_err(|e| err(e.to_string()))?;
    if &saved_subset != subset {
        return Err(TrainError::DifferentSubset { path: path.to_path_buf(), stored: Box::new(saved_subset), given: Box::new(subset.clone()) });
    }
    let step: usize = field("step")?.parse().map_err(|_| err("the metadata's step is not a number".into()))?;
    let history: History = meta.get("curves").map(|s| serde_json::from_str(s).map_err(|e| err(e.to_string()))).transpose()?.unwrap_or_default();
    let position = meta.get("data_stream").map(|s| serde_json::from_str(s).map_err(|e| err(e.to_string()))).transpose()?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| err(e.to_string()))?;
    let get = |name: &str| -> Result<Tensor> { read_tensor(&st, name).map_err(err) };
    let device = model.device();
    tch::no_grad(|| -> Result<()> {
        copy_variables(model, |_| true, get, err)?;
        for i in 0..opt.names.len() {
            let n = opt.names[i].clone();
            opt.exp_avg[i].copy_(&get(&format!("optimizer.exp_avg.{n}"))?.to_device(device));
            opt.exp_avg_sq[i].copy_(&get(&format!("optimizer.exp_avg_sq.{n}"))?.to_device(device));
        }
        let steps = Vec::<i64>::try_from(get("optimizer.step")?).map_err(|e| err(e.to_string()))?;
        if steps.len() != opt.steps.len() {
            return Err(err(format!("optimizer.step has {} entries, the optimiser {}", steps.len(), opt.steps.len())));
        }
        opt.steps = steps;
        Ok(())
    })?;
    Ok((step, history, position))
}
