//! ResNet-50 in torchvision's layout (`torchvision/models/resnet.py`; He et al.,
//! *Deep Residual Learning for Image Recognition*, CVPR 2016, with the v1.5
//! stride on the 3x3 convolution), returning the `layer4` map before pooling.
//!
//! This is the "base design" backbone of HaMeR's ablation (Table 5 of the paper).
//! Parameter and buffer names are torchvision's (`conv1`, `bn1`, `layer{1..4}.{i}.conv{1,2,3}`,
//! `.bn{1,2,3}`, `.downsample.0`/`.downsample.1`, each BatchNorm with `weight`, `bias`,
//! `running_mean`, `running_var`, `num_batches_tracked`), so a torchvision state dict
//! without `fc.*` loads one to one. Width-scaled presets keep the layout and divide
//! every channel count, for CPU experiments.
//!
//! BatchNorm follows PyTorch: in training it normalises with the batch statistics
//! and updates the running ones (momentum 0.1, unbiased variance) and the batch
//! counter; in evaluation it uses the running statistics.
//!
//! ```
//! use tch::{nn, nn::ModuleT, Device, Kind, Tensor};
//! use vit::resnet::{Config, ResNet};
//! let vs = nn::VarStore::new(Device::Cpu);
//! let cfg = Config::resnet50_w8();
//! let net = ResNet::new(vs.root() / "backbone", &cfg).unwrap();
//! let x = Tensor::zeros([1, 3, 256, 192], (Kind::Float, Device::Cpu));
//! assert_eq!(net.forward_t(&x, false).size(), vec![1, cfg.out_channels(), 8, 6]);
//! ```
use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, nn::ModuleT, Kind, Tensor};

use crate::backbone::{Backbone, ConfigError};

/// Architecture of a [`ResNet`] with bottleneck blocks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Bottleneck blocks per stage (`[3, 4, 6, 3]` for ResNet-50).
    pub layers: [i64; 4],
    /// Stem width and `planes` of stage 1 (64 in torchvision); stage k has
    /// `width * 2^(k-1)` planes and `4x` that many output channels.
    pub width: i64,
    /// Input channels.
    pub in_chans: i64,
    /// Expected input `[height, width]` in pixels (any multiple of 32 works).
    pub img_size: [i64; 2],
    /// BatchNorm epsilon (1e-5 in torchvision).
    pub bn_eps: f64,
    /// BatchNorm running-statistics momentum (0.1 in torchvision).
    pub bn_momentum: f64,
}

/// Channel expansion of a bottleneck block.
const EXPANSION: i64 = 4;

impl Config {
    /// Channels of the `layer4` map: `8 * 4 * width` (2048 for ResNet-50).
    pub const fn out_channels(&self) -> i64 {
        self.width * 8 * EXPANSION
    }

    /// Checks that the numbers describe a buildable network.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad field: a stage without blocks, a
    /// non-positive width or input channel count, an input side below 32 pixels, or a BatchNorm
    /// epsilon that is not positive or a momentum outside `[0, 1]` (both under `bn_eps`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &'static str, message: String| Err(ConfigError::Invalid { field, message });
        if self.layers.iter().any(|&n| n < 1) {
            return bad("layers", format!("every stage needs at least one block, got {:?}", self.layers));
        }
        if self.width < 1 || self.in_chans < 1 {
            return bad("width", format!("width {} and in_chans {} must be positive", self.width, self.in_chans));
        }
        if self.img_size.iter().any(|&s| s < 32) {
            return bad("img_size", format!("input must be at least 32x32, got {:?}", self.img_size));
        }
        if self.bn_eps.is_nan() || self.bn_eps <= 0.0 || !(0.0..=1.0).contains(&self.bn_momentum) {
            return bad("bn_eps", format!("eps {} must be positive, momentum {} in [0, 1]", self.bn_eps, self.bn_momentum));
        }
        Ok(())
    }

    const fn with_width(width: i64) -> Self {
        Self { layers: [3, 4, 6, 3], width, in_chans: 3, img_size: [256, 192], bn_eps: 1e-5, bn_momentum: 0.1 }
    }

    /// torchvision's `resnet50`: 2048 output channels, 23.5 M parameters without `fc`.
    pub const fn resnet50() -> Self {
        Self::with_width(64)
    }

    /// ResNet-50 layout at half width (1024 output channels).
    pub const fn resnet50_w32() -> Self {
        Self::with_width(32)
    }

    /// ResNet-50 layout at quarter width (512 output channels).
    pub const fn resnet50_w16() -> Self {
        Self::with_width(16)
    }

    /// ResNet-50 layout at one eighth width (256 output channels), for tests.
    pub const fn resnet50_w8() -> Self {
        Self::with_width(8)
    }
}

/// PyTorch's `BatchNorm2d` including its `num_batches_tracked` counter, so a
/// torchvision state dict matches key for key.
#[derive(Debug)]
pub struct BatchNorm2d {
    bn: nn::BatchNorm,
    num_batches_tracked: Tensor,
    eps: f64,
    momentum: f64,
}

impl BatchNorm2d {
    /// Weight 1, bias 0, running mean 0, running var 1 (torchvision's init).
    pub fn new(p: nn::Path, channels: i64, cfg: &Config) -> Self {
        let bn_cfg = nn::BatchNormConfig {
            eps: cfg.bn_eps,
            momentum: cfg.bn_momentum,
            ws_init: nn::Init::Const(1.0),
            bs_init: nn::Init::Const(0.0),
            ..Default::default()
        };
        let bn = nn::batch_norm2d(&p, channels, bn_cfg);
        let counter = Tensor::zeros([], (Kind::Int64, p.device()));
        let num_batches_tracked = p.add("num_batches_tracked", counter, false);
        Self { bn, num_batches_tracked, eps: cfg.bn_eps, momentum: cfg.bn_momentum }
    }
}

/// Sums per-channel statistics over the processes of a data-parallel run, differentiably
/// (a sum whose backward sums the gradient over the processes), for synchronised BatchNorm
/// ([`set_sync_batch_norm`]).
pub trait StatsReducer {
    /// The sum of `t` (a 1-D float tensor) over the processes.
    ///
    /// # Errors
    /// Why the sum could not be made (a process gone, a timeout).
    fn sum(&self, t: &Tensor) -> Result<Tensor, String>;
}

/// This thread's synchronised-BatchNorm reducer and the first error of its sums.
struct SyncState {
    reducer: std::sync::Arc<dyn StatsReducer>,
    error: Option<String>,
}

thread_local! {
    static SYNC_BN: std::cell::RefCell<Option<SyncState>> = const { std::cell::RefCell::new(None) };
}

/// Makes the BatchNorm layers this thread runs in training use the statistics of the
/// whole data-parallel batch (PyTorch's `SyncBatchNorm`): each layer sums the per-channel
/// count and `Σx`, then `Σ(x − mean)²`, over the processes through `reducer` (whose
/// backward sums the gradient over them, so every process's input gets the whole batch's
/// gradient), normalises with the global mean and (biased) variance and updates its running statistics
/// with them (the running variance unbiased by the global count). `None` ends it.
pub fn set_sync_batch_norm(reducer: Option<std::sync::Arc<dyn StatsReducer>>) {
    SYNC_BN.with(|s| *s.borrow_mut() = reducer.map(|reducer| SyncState { reducer, error: None }));
}

/// The first error of the synchronised layers' sums since the last call (their output is
/// then this process's own statistics' and must not be trusted).
pub fn take_sync_batch_norm_error() -> Option<String> {
    SYNC_BN.with(|s| s.borrow_mut().as_mut().and_then(|st| st.error.take()))
}

impl BatchNorm2d {
    /// The synchronised training forward (see [`set_sync_batch_norm`]); `None` when this
    /// thread has no reducer.
    fn forward_sync(&self, xs: &Tensor) -> Option<Tensor> {
        SYNC_BN.with(|s| {
            let mut guard = s.borrow_mut();
            let st = guard.as_mut()?;
            let c = xs.size()[1];
            let count = (xs.numel() as i64 / c.max(1)) as f64;
            let x = xs.to_kind(Kind::Float);
            let dims = [0i64, 2, 3];
            let mut sum = |t: Tensor| match st.reducer.sum(&t) {
                Ok(g) => g,
                Err(e) => {
                    st.error.get_or_insert(e);
                    t
                }
            };
            // Two passes, as BatchNorm itself computes them: the global mean, then the
            // global sum of squared deviations from it (no cancellation in E[x²] − E[x]²).
            let s1 = sum(Tensor::cat(&[x.sum_dim_intlist(dims.as_slice(), false, Kind::Float), Tensor::from_slice(&[count as f32])], 0));
            let total = s1.double_value(&[c]);
            let mean = s1.narrow(0, 0, c) / total;
            let shape = [1, c, 1, 1];
            let centred = &x - mean.view(shape);
            let var = sum((&centred * &centred).sum_dim_intlist(dims.as_slice(), false, Kind::Float)) / total;
            tch::no_grad(|| {
                let m = self.momentum;
                let unbiased = var.detach() * (total / (total - 1.0).max(1.0));
                let mut rm = self.bn.running_mean.shallow_clone();
                let _ = rm.g_mul_scalar_(1.0 - m).g_add_(&(mean.detach() * m));
                let mut rv = self.bn.running_var.shallow_clone();
                let _ = rv.g_mul_scalar_(1.0 - m).g_add_(&(unbiased * m));
            });
            let mut y = centred * (&var + self.eps).rsqrt().view(shape);
            if let Some(w) = &self.bn.ws {
                y *= w.view(shape);
            }
            if let Some(b) = &self.bn.bs {
                y += b.view(shape);
            }
            Some(y.to_kind(xs.kind()))
        })
    }
}

impl ModuleT for BatchNorm2d {
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        if train {
            // torch increments the counter on every training forward; it only
            // matters with momentum = None, but keeps checkpoints faithful.
            tch::no_grad(|| {
                let mut counter = self.num_batches_tracked.shallow_clone();
                let _ = counter.g_add_scalar_(1);
            });
            if let Some(y) = self.forward_sync(xs) {
                return y;
            }
        }
        self.bn.forward_t(xs, train)
    }
}

fn conv(p: nn::Path, c_in: i64, c_out: i64, k: i64, stride: i64, padding: i64) -> nn::Conv2D {
    let cfg = nn::ConvConfig { stride, padding, bias: false, ..Default::default() };
    nn::conv2d(p, c_in, c_out, k, cfg)
}

/// torchvision's `Bottleneck`: 1x1 → 3x3 (stride) → 1x1 with a projection shortcut when needed.
#[derive(Debug)]
struct Bottleneck {
    conv1: nn::Conv2D,
    bn1: BatchNorm2d,
    conv2: nn::Conv2D,
    bn2: BatchNorm2d,
    conv3: nn::Conv2D,
    bn3: BatchNorm2d,
    downsample: Option<(nn::Conv2D, BatchNorm2d)>,
}

impl Bottleneck {
    fn new(p: nn::Path, c_in: i64, planes: i64, stride: i64, cfg: &Config) -> Self {
        let c_out = planes * EXPANSION;
        let downsample = (stride != 1 || c_in != c_out).then(|| {
            (conv(&p / "downsample" / "0", c_in, c_out, 1, stride, 0), BatchNorm2d::new(&p / "downsample" / "1", c_out, cfg))
        });
        Self {
            conv1: conv(&p / "conv1", c_in, planes, 1, 1, 0),
            bn1: BatchNorm2d::new(&p / "bn1", planes, cfg),
            conv2: conv(&p / "conv2", planes, planes, 3, stride, 1),
            bn2: BatchNorm2d::new(&p / "bn2", planes, cfg),
            conv3: conv(&p / "conv3", planes, c_out, 1, 1, 0),
            bn3: BatchNorm2d::new(&p / "bn3", c_out, cfg),
            downsample,
        }
    }
}

impl ModuleT for Bottleneck {
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let ys = self.bn1.forward_t(&self.conv1.forward(xs), train).relu();
        let ys = self.bn2.forward_t(&self.conv2.forward(&ys), train).relu();
        let ys = self.bn3.forward_t(&self.conv3.forward(&ys), train);
        let shortcut = match &self.downsample {
            Some((c, bn)) => bn.forward_t(&c.forward(xs), train),
            None => xs.shallow_clone(),
        };
        (ys + shortcut).relu()
    }
}

/// The stem (`conv1`, `bn1`, max-pool) and the first `layers.len()` stages of a ResNet:
/// `B x 3 x H x W` → `B x channels() x H/2^(k+1) x W/2^(k+1)` after k stages. The whole
/// [`ResNet`] is the four-stage trunk; fewer stages are the CNN part of a hybrid ViT
/// ([`crate::vit::Hybrid`]).
#[derive(Debug)]
pub(crate) struct Trunk {
    conv1: nn::Conv2D,
    bn1: BatchNorm2d,
    stages: Vec<Vec<Bottleneck>>,
    channels: i64,
}

impl Trunk {
    /// Creates the variables under `p` with torchvision's init (Kaiming-normal
    /// fan-out convolutions, BatchNorm 1/0); `cfg.layers` is ignored for `layers`.
    pub(crate) fn new(p: &nn::Path, cfg: &Config, layers: &[i64]) -> Self {
        let conv1 = conv(p / "conv1", cfg.in_chans, cfg.width, 7, 2, 3);
        let bn1 = BatchNorm2d::new(p / "bn1", cfg.width, cfg);
        let mut c_in = cfg.width;
        let mut stages = Vec::with_capacity(layers.len());
        for (k, &blocks) in layers.iter().enumerate() {
            let planes = cfg.width << k;
            let stride = if k == 0 { 1 } else { 2 };
            let stage_path = p / format!("layer{}", k + 1);
            let stage = (0..blocks)
                .map(|i| {
                    let block = Bottleneck::new(&stage_path / i, c_in, planes, if i == 0 { stride } else { 1 }, cfg);
                    c_in = planes * EXPANSION;
                    block
                })
                .collect();
            stages.push(stage);
        }
        let trunk = Self { conv1, bn1, stages, channels: c_in };
        trunk.kaiming_init();
        trunk
    }

    /// Channels of the last stage's output.
    pub(crate) fn channels(&self) -> i64 {
        self.channels
    }

    /// torchvision initialises convolutions with `kaiming_normal_(mode="fan_out", nonlinearity="relu")`.
    fn kaiming_init(&self) {
        let mut convs = vec![&self.conv1];
        for block in self.stages.iter().flatten() {
            convs.extend([&block.conv1, &block.conv2, &block.conv3]);
            if let Some((c, _)) = &block.downsample {
                convs.push(c);
            }
        }
        tch::no_grad(|| {
            for c in convs {
                let size = c.ws.size();
                let fan_out = (size[0] * size[2] * size[3]) as f64;
                let std = (2.0 / fan_out).sqrt();
                let mut ws = c.ws.shallow_clone();
                let _ = ws.normal_(0.0, std);
            }
        });
    }
}

impl ModuleT for Trunk {
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let x = self.bn1.forward_t(&self.conv1.forward(xs), train).relu();
        let mut x = x.max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
        for block in self.stages.iter().flatten() {
            x = block.forward_t(&x, train);
        }
        x
    }
}

/// ResNet trunk: `B x 3 x H x W` → `layer4` map `B x out_channels x H/32 x W/32`.
#[derive(Debug)]
pub struct ResNet {
    trunk: Trunk,
    cfg: Config,
}

impl ResNet {
    /// Creates the variables under `p` with torchvision's init (Kaiming-normal
    /// fan-out convolutions, BatchNorm 1/0).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] when `cfg` fails [`Config::validate`].
    pub fn new(p: nn::Path, cfg: &Config) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Self { trunk: Trunk::new(&p, cfg, &cfg.layers), cfg: cfg.clone() })
    }

    /// The architecture this network was built with.
    pub fn config(&self) -> &Config {
        &self.cfg
    }
}

impl ModuleT for ResNet {
    /// `B x 3 x H x W` → `B x C x ceil(H/32) x ceil(W/32)`.
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        self.trunk.forward_t(xs, train)
    }
}

impl Backbone for ResNet {
    fn out_channels(&self) -> i64 {
        self.cfg.out_channels()
    }

    fn input_hw(&self) -> (i64, i64) {
        (self.cfg.img_size[0], self.cfg.img_size[1])
    }
}
