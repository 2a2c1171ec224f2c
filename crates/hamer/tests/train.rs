//! The trainer end to end on a few synthetic studio samples: the loss falls,
//! the trained model beats the mean-pose baseline on held-out samples, and a
//! run stopped half way and resumed ends with exactly the weights of the
//! uninterrupted run.
use std::sync::Arc;

use hamer::data::augment::AugmentConfig;
use hamer::data::synth::{Domain, HandModels, SynthConfig, World};
use hamer::evaluate::{evaluate, EvalOptions};
use hamer::model::{BackboneSpec, Config, HeadPreset, HeadSpec};
use hamer::train::{mean_pose_model, train, LrDecay, RunDir, RunOptions, Schedule, TrainConfig};
use heads::losses::LossWeights;
use tch::Device;

fn config(steps: usize) -> TrainConfig {
    let mut vit = vit::vit::Config::tiny();
    vit.img_size = [128, 96];
    TrainConfig {
        seed: 3,
        model: Config { backbone: BackboneSpec::Vit(vit), head: HeadSpec::Preset(HeadPreset::Tiny), focal_length: 2500.0, image_size: 128 },
        schedule: Schedule { steps, batch_size: 8, lr: 1e-3, weight_decay: 1e-4, grad_clip: 1.0, checkpoint_every: 10, eval_every: 0, log_every: 1, warmup_steps: 0, decay: LrDecay::Constant, min_lr_ratio: 0.0 },
        loss: LossWeights::hamer(),
        augment: AugmentConfig::hamer(),
        rescale_factor: 2.0,
        data_fraction: 1.0,
        adversarial: true,
    }
}

fn weights(path: &std::path::Path) -> Vec<(String, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<f32>)> = st
        .tensors()
        .into_iter()
        .filter(|(_, v)| v.dtype() == safetensors::Dtype::F32)
        .map(|(k, v)| (k, v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()))
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

#[test]
fn loss_falls_baseline_is_beaten_and_resume_is_exact() {
    tch::manual_seed(0);
    let hands = HandModels::builtin().unwrap();
    let world = World::new(SynthConfig::single(Domain::Studio, 21, 160, 128), hands).unwrap();
    let samples = world.generate(0..160).unwrap();
    let (train_set, val) = (Arc::new(samples[..128].to_vec()), samples[128..].to_vec());
    let hands = HandModels::builtin().unwrap();
    let tmp = std::env::temp_dir().join(format!("hamer-train-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let cfg = config(40);
    let opts = RunOptions { device: Device::Cpu, resume: false, progress: false, stop_after: None };

    // Uninterrupted run.
    tch::manual_seed(1);
    let full = RunDir::new(tmp.join("full"));
    let s = train(&cfg, &hands, train_set.clone(), &val, &full, &opts).unwrap();
    assert_eq!(s.steps, 40);
    let losses: Vec<f64> = s.loss_curve.iter().map(|p| p.1).collect();
    let first = losses[..8].iter().sum::<f64>() / 8.0;
    let last = losses[losses.len() - 8..].iter().sum::<f64>() / 8.0;
    assert!(last < 0.9 * first, "loss did not fall: first {first:.4}, last {last:.4}");

    // Trained model vs the mean-pose baseline on held-out samples.
    let trained = hamer::checkpoint::load(&full.model(), None, hands.right(), Device::Cpu).unwrap();
    let eval_opts = EvalOptions { batch_size: 16, rescale_factor: 2.0 };
    let pck = |m: &hamer::model::Hamer| evaluate(m, &val, &eval_opts).unwrap().report.pck.all.thr_0_1.unwrap();
    let baseline = mean_pose_model(&cfg, &hands, &train_set, Device::Cpu).unwrap();
    let (p_trained, p_base) = (pck(&trained), pck(&baseline));
    // 40 small steps are far from convergence (see the ablation for trained figures), but the
    // model must already place keypoints better than the constant mean hand.
    assert!(p_trained > 2.0 * p_base + 0.01, "trained PCK@0.1 {p_trained:.3} vs mean-pose {p_base:.3}");

    // Stopped at step 20 (a checkpoint), then resumed.
    tch::manual_seed(1);
    let split = RunDir::new(tmp.join("split"));
    let half = train(&cfg, &hands, train_set.clone(), &val, &split, &RunOptions { stop_after: Some(20), ..opts.clone() }).unwrap();
    assert_eq!(half.steps, 20);
    assert!(!split.model().exists(), "an unfinished run must not write the final weights");
    let resumed = train(&cfg, &hands, train_set.clone(), &val, &split, &RunOptions { resume: true, ..opts.clone() }).unwrap();
    assert_eq!((resumed.resumed_from, resumed.steps, resumed.steps_run), (Some(20), 40, 20));
    assert_eq!(resumed.loss_curve.len(), 40);
    let (a, b) = (weights(&full.model()), weights(&split.model()));
    assert_eq!(a.len(), b.len());
    let mut max_diff = 0f32;
    for ((ka, va), (kb, vb)) in a.iter().zip(&b) {
        assert_eq!(ka, kb);
        for (x, y) in va.iter().zip(vb) {
            max_diff = max_diff.max((x - y).abs());
        }
    }
    assert!(max_diff < 1e-5, "resumed weights differ from the uninterrupted run by {max_diff}");

    // A different config cannot resume this run's checkpoint.
    let err = train(&config(50), &hands, train_set, &val, &split, &RunOptions { resume: true, ..opts }).unwrap_err();
    assert!(err.to_string().contains("different train config"), "{err}");
    std::fs::remove_dir_all(&tmp).unwrap();
}
