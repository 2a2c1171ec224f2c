//! The trainer end to end on a few synthetic studio samples: the loss falls and
//! the model fits its (small, unaugmented) training set far better than the
//! mean-pose baseline, a run stopped half way and resumed ends with exactly the
//! weights of the uninterrupted run, and 2D keypoint pretraining learns and
//! initialises a HaMeR run. Held-out figures come from the ablation
//! (`cargo xtask ablate`, docs/results/).
use std::sync::Arc;

use data::augment::AugmentConfig;
use data::sample::Sample;
use data::synth::{Domain, HandModels, SynthConfig, World};
use hamer::evaluate::{evaluate, mean_pose_model, EvalOptions};
use hamer::model::{BackboneSpec, Config, HeadPreset, HeadSpec};
use hamer::train::{BackboneInit, LrDecay, Objective, RunDir, RunOptions, Schedule, Subset, TrainConfig, TrainData, TrainError, TrainSummary, Trainer};
use tch::Device;

/// libtorch's random generator is global: tests that seed it must not interleave.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn config(steps: usize) -> TrainConfig {
    let mut vit = vit::vit::Config::tiny();
    vit.img_size = [128, 96];
    // Drop-path draws from libtorch's generator: the resume check covers them.
    vit.drop_path_rate = 0.1;
    TrainConfig {
        objective: Objective::hamer(),
        backbone_init: None,
        seed: 3,
        model: Config { backbone: BackboneSpec::Vit(vit), head: HeadSpec::Preset(HeadPreset::Tiny), focal_length: 2500.0, image_size: 128 },
        schedule: Schedule { steps, batch_size: 8, lr: 1e-3, weight_decay: 1e-4, grad_clip: 1.0, checkpoint_every: 10, eval_every: 0, log_every: 1, warmup_steps: 0, decay: LrDecay::Constant, min_lr_ratio: 0.0, backbone_lr_ratio: 1.0 },
        augment: AugmentConfig::hamer(),
        rescale_factor: 2.0,
    }
}

/// A fresh run of `cfg` on all of `samples` in `run`, trained by [`hamer::train::run`].
fn train(cfg: &TrainConfig, hands: &HandModels, samples: &Arc<Vec<Sample>>, val: &[Sample], run: &RunDir, opts: &RunOptions) -> Result<TrainSummary, TrainError> {
    let mut trainer = Trainer::new(cfg.clone(), hands, TrainData::all(samples.clone()), run.clone(), Device::Cpu)?;
    hamer::train::run(&mut trainer, val, opts)
}

/// The same, continued from the run's resume state.
fn resume(cfg: &TrainConfig, hands: &HandModels, data: TrainData, val: &[Sample], run: &RunDir, opts: &RunOptions) -> Result<TrainSummary, TrainError> {
    let mut trainer = Trainer::resume(cfg.clone(), hands, data, run.clone(), Device::Cpu)?;
    hamer::train::run(&mut trainer, val, opts)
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
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(0);
    let hands = HandModels::builtin().unwrap();
    let world = World::new(SynthConfig::single(Domain::Studio, 21, 160, 128), hands).unwrap();
    let samples = world.generate(0..160).unwrap();
    // Sixteen samples without augmentation: a test of fitting (gradients reach every
    // parameter, labels and predictions agree), not of generalisation.
    let (train_set, val) = (Arc::new(samples[..16].to_vec()), samples[128..].to_vec());
    let hands = HandModels::builtin().unwrap();
    let tmp = std::env::temp_dir().join(format!("hamer-train-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let mut cfg = config(80);
    cfg.augment = AugmentConfig::none();
    let opts = RunOptions::default();
    let all = || TrainData::all(train_set.clone());

    // Uninterrupted run.
    tch::manual_seed(1);
    let full = RunDir::new(tmp.join("full"));
    let s = train(&cfg, &hands, &train_set, &val, &full, &opts).unwrap();
    assert_eq!(s.steps, 80);
    let losses: Vec<f64> = s.loss_curve.iter().map(|p| p.1).collect();
    let first = losses[..8].iter().sum::<f64>() / 8.0;
    let last = losses[losses.len() - 8..].iter().sum::<f64>() / 8.0;
    assert!(last < 0.7 * first, "loss did not fall: first {first:.4}, last {last:.4}");

    // Trained model vs the mean-pose baseline on the samples it was trained on.
    let trained = hamer::checkpoint::load(&full.model(), None, hands.right(), Device::Cpu).unwrap();
    let eval_opts = EvalOptions { batch_size: 16, rescale_factor: 2.0 };
    let pck = |m: &hamer::model::Hamer| evaluate(m, &train_set, &eval_opts).unwrap().report.pck.all.thr_0_1.unwrap();
    let baseline = mean_pose_model(&cfg.model, hands.right(), &train_set, Subset::all(train_set.len()).indices(), cfg.rescale_factor, Device::Cpu).unwrap();
    let (p_trained, p_base) = (pck(&trained), pck(&baseline));
    assert!(p_trained > 2.0 * p_base + 0.05, "trained PCK@0.1 {p_trained:.3} vs mean-pose {p_base:.3}");

    // Stopped at step 40 (a checkpoint), then resumed, with libtorch's generator in
    // another state before each part (as in a process that ran other work first): the
    // run seeds it itself, so initialisation and drop-path draws do not depend on that.
    tch::manual_seed(99);
    let split = RunDir::new(tmp.join("split"));
    let half = train(&cfg, &hands, &train_set, &val, &split, &RunOptions { stop_after: Some(40), ..opts.clone() }).unwrap();
    assert_eq!(half.steps, 40);
    assert!(!split.model().exists(), "an unfinished run must not write the final weights");
    // A stop request (what the grid's cell processes get when the grid ends) writes a
    // resume checkpoint at the end of the current step, between checkpoint intervals.
    let _ = tch::Tensor::randn([1000], (tch::Kind::Float, Device::Cpu));
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let err = resume(&cfg, &hands, all(), &val, &split, &RunOptions { stop: Some(stop), ..opts.clone() }).unwrap_err();
    assert!(matches!(err, hamer::train::TrainError::Stopped { step: 41 }), "{err}");
    let _ = tch::Tensor::randn([1000], (tch::Kind::Float, Device::Cpu));
    let resumed = resume(&cfg, &hands, all(), &val, &split, &opts).unwrap();
    assert_eq!((resumed.resumed_from, resumed.steps, resumed.steps_run), (Some(41), 80, 39));
    assert_eq!(resumed.loss_curve.len(), 80);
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

    // A different config cannot resume this run's checkpoint, nor a different subset.
    let err = resume(&TrainConfig { augment: AugmentConfig::none(), ..config(90) }, &hands, all(), &val, &split, &opts).unwrap_err();
    assert!(err.to_string().contains("different train config"), "{err}");
    let half_data = TrainData::new(train_set.clone(), Subset::fraction(train_set.len(), 0.5, cfg.seed).unwrap());
    let err = resume(&cfg, &hands, half_data, &val, &split, &opts).unwrap_err().to_string();
    assert!(err.contains("different training subset") && err.contains("16 of 16") && err.contains("8 of 16"), "{err}");
    // A fresh-run folder has no state to resume.
    let err = resume(&cfg, &hands, all(), &val, &RunDir::new(tmp.join("none")), &opts).unwrap_err();
    assert!(matches!(err, TrainError::NoResumeState { .. }) && !tmp.join("none").exists(), "{err}");
    std::fs::remove_dir_all(&tmp).unwrap();
}

#[test]
fn keypoint_pretraining_learns_and_initialises_a_hamer_run() {
    use hamer::train::keypoint_head::KeypointHead;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let hands = HandModels::builtin().unwrap();
    let world = World::new(SynthConfig::single(Domain::Studio, 23, 48, 128), HandModels::builtin().unwrap()).unwrap();
    let samples = Arc::new(world.generate(0..48).unwrap());
    let tmp = std::env::temp_dir().join(format!("hamer-pretrain-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let opts = RunOptions::default();

    // Soft-argmax keypoints lie in the backbone's window of the crop (x in [-3/8, 3/8]).
    tch::manual_seed(0);
    let model = hamer::model::Hamer::new(&config(1).model, hands.right(), Device::Cpu).unwrap();
    let head = KeypointHead::new(&model);
    let kp = head.forward_t(&model, &tch::Tensor::randn([2, 3, 128, 128], (tch::Kind::Float, Device::Cpu)), false).unwrap();
    assert_eq!(kp.size(), [2, 21, 2]);
    let (x, y) = (kp.select(2, 0), kp.select(2, 1));
    assert!(x.min().double_value(&[]) > -0.375 && x.max().double_value(&[]) < 0.375, "{x}");
    assert!(y.min().double_value(&[]) > -0.5 && y.max().double_value(&[]) < 0.5, "{y}");

    // The keypoint objective fits a small set.
    let mut pre = config(40);
    pre.objective = Objective::Keypoints2d {};
    pre.augment = AugmentConfig::none();
    tch::manual_seed(1);
    let run = RunDir::new(tmp.join("pre"));
    let s = train(&pre, &hands, &samples, &samples[..8], &run, &opts).unwrap();
    let losses: Vec<f64> = s.loss_curve.iter().map(|p| p.1).collect();
    let first = losses[..8].iter().sum::<f64>() / 8.0;
    let last = losses[losses.len() - 8..].iter().sum::<f64>() / 8.0;
    assert!(last < 0.8 * first, "keypoint loss did not fall: first {first:.4}, last {last:.4}");
    let pre_weights = weights(&run.model());
    assert!(pre_weights.iter().any(|(k, _)| k.starts_with("keypoint_head.")));

    // A HaMeR run starts from those backbone weights (a vanishing learning rate keeps them).
    let mut fine = config(1);
    fine.backbone_init = Some(BackboneInit::File(run.model()));
    fine.schedule.lr = 1e-20;
    let run2 = RunDir::new(tmp.join("fine"));
    train(&fine, &hands, &samples, &[], &run2, &opts).unwrap();
    let fine_weights = weights(&run2.model());
    let backbone: Vec<_> = pre_weights.iter().filter(|(k, _)| k.starts_with("backbone.")).collect();
    assert!(!backbone.is_empty());
    for (k, v) in backbone {
        let (_, w) = fine_weights.iter().find(|(kk, _)| kk == k).unwrap_or_else(|| panic!("{k} missing"));
        let diff = v.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(diff < 1e-6, "{k} differs by {diff}");
    }

    // `backbone_lr_ratio`: 0 freezes the backbone while the head learns; 0.1 moves the
    // backbone by about a tenth of what the full learning rate does (Adam's first steps
    // move each weight by about lr).
    let moved = |ratio: f64, name: &str| {
        let mut cfg = config(3);
        cfg.backbone_init = Some(BackboneInit::File(run.model()));
        cfg.schedule.backbone_lr_ratio = ratio;
        tch::manual_seed(2);
        let dir = RunDir::new(tmp.join(name));
        train(&cfg, &hands, &samples, &[], &dir, &opts).unwrap();
        let w = weights(&dir.model());
        let max_change = |prefix: &str| {
            let mut m = 0f32;
            for (k, v) in w.iter().filter(|(k, _)| k.starts_with(prefix)) {
                if let Some((_, p)) = pre_weights.iter().find(|(kk, _)| kk == k) {
                    m = m.max(v.iter().zip(p).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max));
                }
            }
            m
        };
        max_change("backbone.")
    };
    let (frozen, tenth, full) = (moved(0.0, "frozen"), moved(0.1, "tenth"), moved(1.0, "full"));
    assert_eq!(frozen, 0.0, "a frozen backbone changed");
    assert!(full > 1e-4 && tenth > 0.02 * full && tenth < 0.5 * full, "backbone changes: 0.1 -> {tenth}, 1.0 -> {full}");
    let mut bad_cfg = config(3);
    bad_cfg.schedule.backbone_lr_ratio = 1.5;
    let err = train(&bad_cfg, &hands, &samples, &[], &RunDir::new(tmp.join("ratio")), &opts).unwrap_err().to_string();
    assert!(err.contains("backbone_lr_ratio"), "{err}");

    // A checkpoint without the backbone is refused with the key named.
    let bad = tmp.join("bad.safetensors");
    let t = tch::Tensor::zeros([2], (tch::Kind::Float, Device::Cpu));
    tch::Tensor::write_safetensors(&[("mano_head.x", t)], &bad).unwrap();
    fine.backbone_init = Some(BackboneInit::File(bad));
    let err = train(&fine, &hands, &samples, &[], &RunDir::new(tmp.join("bad")), &opts).unwrap_err().to_string();
    assert!(err.contains("backbone_init") && err.contains("backbone."), "{err}");
    assert!(!tmp.join("bad").exists(), "a refused run must leave no folder");
    #[cfg(unix)]
    {
        // A path that cannot be recorded in config.toml is an error, not a panic.
        use std::os::unix::ffi::OsStrExt;
        fine.backbone_init = Some(BackboneInit::File(std::path::PathBuf::from(std::ffi::OsStr::from_bytes(b"/tmp/init-\xff.safetensors"))));
        let err = train(&fine, &hands, &samples, &[], &RunDir::new(tmp.join("utf8")), &opts).unwrap_err().to_string();
        assert!(err.contains("TOML"), "{err}");
        assert!(!tmp.join("utf8").exists());
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}
