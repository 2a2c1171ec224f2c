//! The plain Vision Transformer of ViTPose as HaMeR uses it (`hamer/models/backbones/vit.py`,
//! itself from ViTPose's `mmpose/models/backbones/vit.py`; Xu et al., *ViTPose*, NeurIPS 2022).
//!
//! The details that make the numbers of an official checkpoint come out (each
//! measured in `tests/fixtures/hamer_parity/README.md`):
//! - the patch embedding is a `Conv2d(kernel 16, stride 16, padding 2)`, so a
//!   256x192 input gives 16x12 tokens;
//! - `pos_embed` has one extra slot (a class slot without class token): slot 0 is
//!   added to *every* token, `x + pos_embed[:, 1:] + pos_embed[:, :1]`;
//! - LayerNorm eps 1e-6, exact (erf) GELU, q scaled by `head_dim^-0.5`;
//! - a final `last_norm`, and the tokens leave as a `B x C x Hp x Wp` map.
//!
//! Path segments equal the official state-dict keys (`patch_embed.proj`, `pos_embed`,
//! `blocks.{i}.norm1`, `blocks.{i}.attn.qkv`, `blocks.{i}.attn.proj`, `blocks.{i}.norm2`,
//! `blocks.{i}.mlp.fc1`, `blocks.{i}.mlp.fc2`, `last_norm`).
//!
//! Not in HaMeR: an optional [`Hybrid`] patch embedding (a ResNet trunk under
//! `patch_embed.backbone`, then a 1x1 `patch_embed.proj`), the ViT family of the CPU
//! ablation, where a plain ViT trained from scratch does not learn.
//!
//! ```
//! use tch::{nn, nn::ModuleT, Device, Kind, Tensor};
//! use vit::vit::{Config, VisionTransformer};
//! let vs = nn::VarStore::new(Device::Cpu);
//! let cfg = Config::tiny();
//! let net = VisionTransformer::new(vs.root() / "backbone", &cfg).unwrap();
//! let x = Tensor::zeros([2, 3, 256, 192], (Kind::Float, Device::Cpu));
//! let features = net.forward_t(&x, false);
//! assert_eq!(features.size(), vec![2, cfg.embed_dim, 16, 12]);
//! ```
use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, nn::ModuleT, Tensor};

use crate::backbone::{Backbone, ConfigError};

/// A linear layer initialised as ViTPose's `_init_weights` does (weight normal with std 0.02,
/// truncated at ±2 std there — the truncation is not reproduced — and zero bias); tch's
/// default would start about 5x larger at width 192. Loaded checkpoints overwrite it.
fn vitpose_linear(p: nn::Path, in_dim: i64, out_dim: i64, bias: bool) -> nn::Linear {
    let cfg = nn::LinearConfig { ws_init: nn::Init::Randn { mean: 0.0, stdev: 0.02 }, bs_init: Some(nn::Init::Const(0.0)), bias };
    nn::linear(p, in_dim, out_dim, cfg)
}

/// Architecture of a [`VisionTransformer`]. Field names follow the keyword
/// arguments of the official `ViT.__init__`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Input size `[height, width]` in pixels the position embedding is made for.
    pub img_size: [i64; 2],
    /// Patch side in pixels.
    pub patch_size: i64,
    /// Input channels (3 for RGB).
    pub in_chans: i64,
    /// Token width C.
    pub embed_dim: i64,
    /// Number of transformer blocks.
    pub depth: i64,
    /// Attention heads; `embed_dim` must be divisible by it.
    pub num_heads: i64,
    /// MLP hidden width = `mlp_ratio * embed_dim`.
    pub mlp_ratio: f64,
    /// Bias on the qkv projection.
    pub qkv_bias: bool,
    /// Stochastic-depth rate of the last block in training (linearly increasing from 0).
    pub drop_path_rate: f64,
    /// Epsilon of every LayerNorm (1e-6 in ViTPose).
    pub layernorm_eps: f64,
    /// ViTPose's patch-embedding `ratio`: stride `patch/ratio`, padding `4 + 2*(ratio/2 - 1)`.
    pub ratio: i64,
    /// Apply `last_norm` to the output tokens.
    pub last_norm: bool,
    /// A hybrid ViT (Dosovitskiy et al., *An Image is Worth 16x16 Words*, ICLR 2021,
    /// section 3.1): the tokens are the 1x1 patches of a ResNet feature map (a 1x1
    /// `patch_embed.proj`) instead of 16x16 pixel patches. Absent, the default and every
    /// official config: ViTPose's single patch convolution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hybrid: Option<Hybrid>,
}

/// The CNN part of a hybrid ViT: the stem and the first `layers.len()` bottleneck
/// stages of a torchvision-layout ResNet ([`crate::resnet`]) at `width` (64 in
/// ResNet-50), under `patch_embed.backbone` (timm's `HybridEmbed` layout). Its output
/// stride `2^(stages + 1)` must equal `patch_size` (16: three stages), ratio 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hybrid {
    /// Bottleneck blocks per stage, 1 to 4 stages (`[3, 4, 6]` for ResNet-50's first three).
    pub layers: Vec<i64>,
    /// Stem width and stage-1 planes.
    pub width: i64,
}

impl Hybrid {
    /// The ResNet config its trunk is built from (torchvision's BatchNorm numbers).
    fn resnet(&self, in_chans: i64, img_size: [i64; 2]) -> crate::resnet::Config {
        crate::resnet::Config { layers: [1; 4], width: self.width, in_chans, img_size, bn_eps: 1e-5, bn_momentum: 0.1 }
    }
}

impl Config {
    /// Padding of the patch-embedding convolution, as ViTPose computes it
    /// (`4 + 2 * (ratio // 2 - 1)`, i.e. 2 for ratio 1).
    pub const fn patch_padding(&self) -> i64 {
        4 + 2 * (self.ratio / 2 - 1)
    }

    /// Stride of the patch-embedding convolution.
    pub const fn patch_stride(&self) -> i64 {
        self.patch_size / self.ratio
    }

    /// Token grid `(Hp, Wp)` the position embedding is stored for.
    pub const fn patch_grid(&self) -> (i64, i64) {
        (self.img_size[0] / self.patch_size * self.ratio, self.img_size[1] / self.patch_size * self.ratio)
    }

    /// Token grid produced by the patch embedding (convolution or hybrid ResNet) for an `h x w` input.
    pub fn grid_for(&self, h: i64, w: i64) -> (i64, i64) {
        if let Some(hybrid) = &self.hybrid {
            // The ResNet's stride-2 convolution, max-pool and stride-2 stages each give ceil(n / 2).
            let halve = |n: i64| (0..hybrid.layers.len() + 1).fold(n, |n, _| (n + 1) / 2);
            return (halve(h), halve(w));
        }
        let (pad, k, s) = (self.patch_padding(), self.patch_size, self.patch_stride());
        ((h + 2 * pad - k) / s + 1, (w + 2 * pad - k) / s + 1)
    }

    /// Width of one attention head.
    pub const fn head_dim(&self) -> i64 {
        self.embed_dim / self.num_heads
    }

    /// Hidden width of the MLP (`int(dim * mlp_ratio)` as in ViTPose).
    pub fn mlp_hidden_dim(&self) -> i64 {
        (self.embed_dim as f64 * self.mlp_ratio) as i64
    }

    /// Checks that the numbers describe a buildable network.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad field: a non-positive input size, a patch
    /// size that is not a positive multiple of `ratio`, a hybrid stem whose stages or output
    /// stride do not fit `patch_size`, an input that gives no patches or another grid than the
    /// position embedding's, a non-positive channel count, width or head count (or a negative
    /// depth), a width not divisible by `num_heads`, an `mlp_ratio` that gives no hidden width,
    /// a `drop_path_rate` outside `[0, 1)` or a `layernorm_eps` that is not positive.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &'static str, message: String| Err(ConfigError::Invalid { field, message });
        if self.img_size.iter().any(|&s| s <= 0) {
            return bad("img_size", format!("sizes must be positive, got {:?}", self.img_size));
        }
        if self.patch_size <= 0 || self.ratio <= 0 || self.patch_size % self.ratio != 0 {
            return bad(
                "patch_size",
                format!("patch_size {} must be positive and divisible by ratio {}", self.patch_size, self.ratio),
            );
        }
        if let Some(hybrid) = &self.hybrid {
            let stages = hybrid.layers.len();
            if !(1..=4).contains(&stages) || hybrid.layers.iter().any(|&n| n < 1) || hybrid.width < 1 {
                return bad(
                    "hybrid",
                    format!("needs 1 to 4 stages of at least one block and a positive width, got {:?} at width {}", hybrid.layers, hybrid.width),
                );
            }
            let stride = 1i64 << (stages + 1);
            if self.ratio != 1 || stride != self.patch_size {
                return bad(
                    "hybrid",
                    format!("{stages} ResNet stages give output stride {stride}, but patch_size is {} (ratio {}); they must agree, with ratio 1", self.patch_size, self.ratio),
                );
            }
        }
        let (gh, gw) = self.grid_for(self.img_size[0], self.img_size[1]);
        if gh <= 0 || gw <= 0 {
            return bad("img_size", format!("input {:?} gives no patches", self.img_size));
        }
        if (gh, gw) != self.patch_grid() {
            return bad(
                "img_size",
                format!(
                    "the patch convolution gives a {gh}x{gw} grid for {:?} but the position embedding is {:?}",
                    self.img_size,
                    self.patch_grid()
                ),
            );
        }
        if self.in_chans <= 0 || self.embed_dim <= 0 || self.depth < 0 || self.num_heads <= 0 {
            return bad("embed_dim", "in_chans, embed_dim, num_heads must be positive, depth >= 0".into());
        }
        if self.embed_dim % self.num_heads != 0 {
            return bad(
                "num_heads",
                format!("embed_dim {} is not divisible by num_heads {}", self.embed_dim, self.num_heads),
            );
        }
        if self.mlp_ratio.is_nan() || self.mlp_ratio <= 0.0 || self.mlp_hidden_dim() <= 0 {
            return bad("mlp_ratio", format!("must give a positive width, got {}", self.mlp_ratio));
        }
        if !(0.0..1.0).contains(&self.drop_path_rate) {
            return bad("drop_path_rate", format!("must be in [0, 1), got {}", self.drop_path_rate));
        }
        if self.layernorm_eps.is_nan() || self.layernorm_eps <= 0.0 {
            return bad("layernorm_eps", format!("must be positive, got {}", self.layernorm_eps));
        }
        Ok(())
    }

    const fn vitpose(embed_dim: i64, depth: i64, num_heads: i64, drop_path_rate: f64) -> Self {
        Self {
            img_size: [256, 192],
            patch_size: 16,
            in_chans: 3,
            embed_dim,
            depth,
            num_heads,
            mlp_ratio: 4.0,
            qkv_bias: true,
            drop_path_rate,
            layernorm_eps: 1e-6,
            ratio: 1,
            last_norm: true,
            hybrid: None,
        }
    }

    /// HaMeR's backbone (`hamer/models/backbones/vit.py: vit()`): ViT-H/16 on a
    /// 256x192 crop, width 1280, 32 blocks, 16 heads, MLP ratio 4, qkv bias,
    /// drop-path 0.55 in training; 630.9 M parameters.
    pub const fn hamer_vit_h() -> Self {
        Self::vitpose(1280, 32, 16, 0.55)
    }

    /// ViTPose-L sized: width 1024, 24 blocks, 16 heads, drop-path 0.5.
    pub const fn vit_l() -> Self {
        Self::vitpose(1024, 24, 16, 0.5)
    }

    /// ViTPose-B sized: width 768, 12 blocks, 12 heads, drop-path 0.3.
    pub const fn vit_b() -> Self {
        Self::vitpose(768, 12, 12, 0.3)
    }

    /// ViT-S sized: width 384, 12 blocks, 6 heads, drop-path 0.1 (for CPU work).
    pub const fn vit_s() -> Self {
        Self::vitpose(384, 12, 6, 0.1)
    }

    /// ViT-Ti sized: width 192, 12 blocks, 3 heads, drop-path 0.1 (for CPU work).
    pub const fn vit_ti() -> Self {
        Self::vitpose(192, 12, 3, 0.1)
    }

    /// A 2-block, width-64 network for tests; same layout as the others.
    pub const fn tiny() -> Self {
        Self::vitpose(64, 2, 2, 0.0)
    }

    /// Builds the config from a whole parity-fixture `config.json` document
    /// (its `backbone` object), see [`Config::from_fixture_json`].
    ///
    /// # Errors
    /// [`ConfigError::Json`] when the document has no `backbone` object, or as
    /// [`Config::from_fixture_json`].
    pub fn from_fixture_config(config_json: &serde_json::Value) -> Result<Self, ConfigError> {
        let backbone = config_json
            .get("backbone")
            .ok_or_else(|| ConfigError::Json { what: "fixture", message: "no \"backbone\" object".into() })?;
        Self::from_fixture_json(backbone)
    }

    /// Builds the config from the `backbone` object of the parity fixture's
    /// `config.json` (the official keyword arguments plus derived numbers),
    /// checking that the derived numbers agree with the ones this crate computes.
    ///
    /// # Errors
    /// [`ConfigError::Json`] when the object has an unknown or missing key or a value of the
    /// wrong type, [`ConfigError::Invalid`] when the numbers fail [`Config::validate`], and
    /// [`ConfigError::Inconsistent`] when it names a class other than a ViT, an inexact GELU, or
    /// states a derived number (`qk_scale`, `head_dim`, `mlp_hidden_dim`, the patch convolution,
    /// `num_patches`, `pos_embed_shape`, `feature_map_hw`) that the architecture does not give.
    pub fn from_fixture_json(backbone: &serde_json::Value) -> Result<Self, ConfigError> {
        let fx: FixtureVit = serde_json::from_value(backbone.clone())
            .map_err(|e| ConfigError::Json { what: "backbone", message: e.to_string() })?;
        fx.into_config()
    }
}

/// The `backbone` object of the fixture's `config.json`: the official
/// `ViT(...)` arguments plus numbers derived from them.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FixtureVit {
    class: String,
    img_size: [i64; 2],
    patch_size: i64,
    in_chans: i64,
    embed_dim: i64,
    depth: i64,
    num_heads: i64,
    head_dim: Option<i64>,
    mlp_ratio: f64,
    mlp_hidden_dim: Option<i64>,
    qkv_bias: bool,
    qk_scale: Option<f64>,
    ratio: i64,
    drop_path_rate: f64,
    last_norm: bool,
    layernorm_eps: f64,
    patch_embed_conv: Option<FixtureConv>,
    num_patches: Option<i64>,
    pos_embed_shape: Option<[i64; 3]>,
    feature_map_hw: Option<[i64; 2]>,
    activation: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FixtureConv {
    kernel: i64,
    stride: i64,
    padding: i64,
}

impl FixtureVit {
    fn into_config(self) -> Result<Config, ConfigError> {
        let cfg = Config {
            img_size: self.img_size,
            patch_size: self.patch_size,
            in_chans: self.in_chans,
            embed_dim: self.embed_dim,
            depth: self.depth,
            num_heads: self.num_heads,
            mlp_ratio: self.mlp_ratio,
            qkv_bias: self.qkv_bias,
            drop_path_rate: self.drop_path_rate,
            layernorm_eps: self.layernorm_eps,
            ratio: self.ratio,
            last_norm: self.last_norm,
            hybrid: None,
        };
        cfg.validate()?;
        let disagree = |field: &'static str, stated: String, derived: String| {
            Err(ConfigError::Inconsistent { field, stated, derived })
        };
        if !self.class.ends_with("ViT") {
            return disagree("class", self.class, "a ViT class".into());
        }
        if let Some(scale) = self.qk_scale {
            let derived = (cfg.head_dim() as f64).powf(-0.5);
            if (scale - derived).abs() > 1e-12 * derived {
                return disagree("qk_scale", scale.to_string(), derived.to_string());
            }
        }
        let checks: [(&'static str, Option<String>, String); 6] = [
            ("head_dim", self.head_dim.map(|v| v.to_string()), cfg.head_dim().to_string()),
            ("mlp_hidden_dim", self.mlp_hidden_dim.map(|v| v.to_string()), cfg.mlp_hidden_dim().to_string()),
            (
                "patch_embed_conv",
                self.patch_embed_conv.map(|c| format!("{}/{}/{}", c.kernel, c.stride, c.padding)),
                format!("{}/{}/{}", cfg.patch_size, cfg.patch_stride(), cfg.patch_padding()),
            ),
            (
                "num_patches",
                self.num_patches.map(|v| v.to_string()),
                (cfg.patch_grid().0 * cfg.patch_grid().1).to_string(),
            ),
            (
                "pos_embed_shape",
                self.pos_embed_shape.map(|v| format!("{v:?}")),
                format!("{:?}", [1, cfg.patch_grid().0 * cfg.patch_grid().1 + 1, cfg.embed_dim]),
            ),
            (
                "feature_map_hw",
                self.feature_map_hw.map(|v| format!("{v:?}")),
                format!("{:?}", [cfg.patch_grid().0, cfg.patch_grid().1]),
            ),
        ];
        for (field, stated, derived) in checks {
            if let Some(stated) = stated {
                if stated != derived {
                    return disagree(field, stated, derived);
                }
            }
        }
        if let Some(act) = self.activation {
            if !act.contains("exact") {
                return disagree("activation", act, "GELU (exact, erf)".into());
            }
        }
        Ok(cfg)
    }
}

fn layer_norm(p: nn::Path, dim: i64, eps: f64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![dim], nn::LayerNormConfig { eps, ..Default::default() })
}

thread_local! {
    /// `(offset, global)`: this thread's batches are rows `offset..` of a global batch of
    /// `global` (0: not a shard). See [`set_batch_shard`].
    static BATCH_SHARD: std::cell::Cell<(i64, i64)> = const { std::cell::Cell::new((0, 0)) };
}

/// Declares that the batches this thread runs from now on are rows `offset..offset + b` of a
/// global batch of `global` samples (data-parallel training: each process computes its slice
/// of the same global batch). Stochastic depth then draws the whole global batch's mask and
/// keeps this slice, so with libtorch's generator seeded alike on every process, each sample
/// is dropped as it would be in one process computing the whole batch. `global` 0 clears it.
pub fn set_batch_shard(offset: i64, global: i64) {
    BATCH_SHARD.with(|s| s.set((offset, global)));
}

/// Stochastic depth (timm's `drop_path`): in training, drops the whole residual
/// branch per sample with probability `p` and rescales the survivors by `1/(1-p)`.
fn drop_path(xs: Tensor, p: f64, train: bool) -> Tensor {
    if !train || p == 0.0 {
        return xs;
    }
    let keep = 1.0 - p;
    let b = xs.size()[0];
    let (offset, global) = BATCH_SHARD.with(std::cell::Cell::get);
    let sharded = global > 0 && offset + b <= global;
    let mut mask_shape = vec![1i64; xs.dim()];
    mask_shape[0] = if sharded { global } else { b };
    let mut mask = Tensor::empty(&mask_shape, (xs.kind(), xs.device())).bernoulli_float_(keep);
    if sharded {
        mask = mask.narrow(0, offset, b);
    }
    xs / keep * mask
}

/// Multi-head self-attention with a fused qkv projection (`blocks.{i}.attn`).
#[derive(Debug)]
struct Attention {
    qkv: nn::Linear,
    proj: nn::Linear,
    num_heads: i64,
}

impl Attention {
    fn new(p: nn::Path, cfg: &Config) -> Self {
        let c = cfg.embed_dim;
        let qkv = vitpose_linear(&p / "qkv", c, 3 * c, cfg.qkv_bias);
        let proj = vitpose_linear(&p / "proj", c, c, true);
        Self { qkv, proj, num_heads: cfg.num_heads }
    }
}

impl Module for Attention {
    /// `B x N x C` → `B x N x C`.
    fn forward(&self, xs: &Tensor) -> Tensor {
        let (b, n, c) = xs.size3().expect("attention input is B x N x C");
        // B x N x 3C -> B x N x 3 x heads x head_dim -> 3 x B x heads x N x head_dim
        let qkv = self.qkv.forward(xs).reshape([b, n, 3, self.num_heads, -1]).permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        // The fused kernel scales the scores by head_dim^-0.5, the same factor
        // ViTPose multiplies q with (qk_scale = None).
        let out = Tensor::scaled_dot_product_attention(&q, &k, &v, None::<Tensor>, 0.0, false, None, false);
        // B x heads x N x head_dim -> B x N x C
        let out = out.transpose(1, 2).reshape([b, n, c]);
        self.proj.forward(&out)
    }
}

/// `fc1 → GELU(erf) → fc2` (`blocks.{i}.mlp`).
#[derive(Debug)]
struct Mlp {
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl Mlp {
    fn new(p: nn::Path, cfg: &Config) -> Self {
        let hidden = cfg.mlp_hidden_dim();
        Self {
            fc1: vitpose_linear(&p / "fc1", cfg.embed_dim, hidden, true),
            fc2: vitpose_linear(&p / "fc2", hidden, cfg.embed_dim, true),
        }
    }
}

impl Module for Mlp {
    fn forward(&self, xs: &Tensor) -> Tensor {
        self.fc2.forward(&self.fc1.forward(xs).gelu("none"))
    }
}

/// Pre-norm transformer block: `x + attn(norm1(x))`, `x + mlp(norm2(x))`.
#[derive(Debug)]
struct Block {
    norm1: nn::LayerNorm,
    attn: Attention,
    norm2: nn::LayerNorm,
    mlp: Mlp,
    drop_path: f64,
}

impl Block {
    fn new(p: nn::Path, cfg: &Config, drop_path: f64) -> Self {
        Self {
            norm1: layer_norm(&p / "norm1", cfg.embed_dim, cfg.layernorm_eps),
            attn: Attention::new(&p / "attn", cfg),
            norm2: layer_norm(&p / "norm2", cfg.embed_dim, cfg.layernorm_eps),
            mlp: Mlp::new(&p / "mlp", cfg),
            drop_path,
        }
    }
}

impl ModuleT for Block {
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let xs = xs + drop_path(self.attn.forward(&self.norm1.forward(xs)), self.drop_path, train);
        &xs + drop_path(self.mlp.forward(&self.norm2.forward(&xs)), self.drop_path, train)
    }
}

/// The ViTPose backbone: image batch `B x 3 x H x W` → feature map `B x C x Hp x Wp`.
#[derive(Debug)]
pub struct VisionTransformer {
    hybrid: Option<crate::resnet::Trunk>,
    proj: nn::Conv2D,
    pos_embed: Tensor,
    blocks: Vec<Block>,
    last_norm: Option<nn::LayerNorm>,
    cfg: Config,
}

impl VisionTransformer {
    /// Creates the variables under `p` (normally `root / "backbone"`) with
    /// ViTPose's random init (checkpoints overwrite it).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] when `cfg` fails [`Config::validate`].
    pub fn new(p: nn::Path, cfg: &Config) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let embed = &p / "patch_embed";
        let hybrid = cfg.hybrid.as_ref().map(|h| {
            let resnet = h.resnet(cfg.in_chans, cfg.img_size);
            crate::resnet::Trunk::new(&(&embed / "backbone"), &resnet, &h.layers)
        });
        let (in_chans, kernel) = match &hybrid {
            Some(trunk) => (trunk.channels(), 1),
            None => (cfg.in_chans, cfg.patch_size),
        };
        // PyTorch's Conv2d default (uniform in ±1/sqrt(fan_in)), which ViTPose keeps for the patch embedding.
        let bound = 1.0 / ((in_chans * kernel * kernel).max(1) as f64).sqrt();
        let conv_cfg = nn::ConvConfig {
            stride: if hybrid.is_some() { 1 } else { cfg.patch_stride() },
            padding: if hybrid.is_some() { 0 } else { cfg.patch_padding() },
            ws_init: nn::Init::Uniform { lo: -bound, up: bound },
            bs_init: nn::Init::Uniform { lo: -bound, up: bound },
            ..Default::default()
        };
        let proj = nn::conv2d(&embed / "proj", in_chans, cfg.embed_dim, kernel, conv_cfg);
        let (gh, gw) = cfg.patch_grid();
        // ViTPose initialises pos_embed with trunc_normal(std=0.02).
        let pos_embed = p.var("pos_embed", &[1, gh * gw + 1, cfg.embed_dim], nn::Init::Randn { mean: 0.0, stdev: 0.02 });
        let blocks = (0..cfg.depth)
            .map(|i| {
                // torch.linspace(0, drop_path_rate, depth)[i]
                let rate = if cfg.depth > 1 { cfg.drop_path_rate * i as f64 / (cfg.depth - 1) as f64 } else { 0.0 };
                Block::new(&p / "blocks" / i, cfg, rate)
            })
            .collect();
        let last_norm = cfg.last_norm.then(|| layer_norm(&p / "last_norm", cfg.embed_dim, cfg.layernorm_eps));
        Ok(Self { hybrid, proj, pos_embed, blocks, last_norm, cfg: cfg.clone() })
    }

    /// The architecture this network was built with.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Position embedding of the patch tokens for a `gh x gw` grid, `1 x gh*gw x C`,
    /// with slot 0 already added (ViTPose adds `pos_embed[:, :1]` to every token).
    fn patch_pos_embed(&self, gh: i64, gw: i64) -> Tensor {
        let cls = self.pos_embed.narrow(1, 0, 1);
        let (sh, sw) = self.cfg.patch_grid();
        let patches = self.pos_embed.narrow(1, 1, sh * sw);
        let patches = if (gh, gw) == (sh, sw) { patches } else { resize_patch_pos_embed(&patches, (sh, sw), (gh, gw)) };
        patches + cls
    }

    /// Tokens after the blocks and `last_norm`: `B x N x C` (and the grid).
    pub fn forward_tokens(&self, xs: &Tensor, train: bool) -> (Tensor, (i64, i64)) {
        // B x 3 x H x W -> B x C x Hp x Wp
        let x = match &self.hybrid {
            Some(trunk) => self.proj.forward(&trunk.forward_t(xs, train)),
            None => self.proj.forward(xs),
        };
        let (_, _, gh, gw) = x.size4().expect("patch embedding gives B x C x Hp x Wp");
        // B x C x Hp x Wp -> B x N x C, tokens in row-major grid order
        let mut x = x.flatten(2, 3).transpose(1, 2) + self.patch_pos_embed(gh, gw);
        for block in &self.blocks {
            x = block.forward_t(&x, train);
        }
        if let Some(norm) = &self.last_norm {
            x = norm.forward(&x);
        }
        (x, (gh, gw))
    }
}

/// Resizes the patch part `1 x (sh*sw) x C` of a position embedding to a
/// `gh x gw` grid with bicubic interpolation (align_corners = false), as
/// ViTPose's checkpoint loader does for a different input size.
pub fn resize_patch_pos_embed(patches: &Tensor, (sh, sw): (i64, i64), (gh, gw): (i64, i64)) -> Tensor {
    let c = patches.size()[2];
    // 1 x N x C -> 1 x C x sh x sw
    let grid = patches.reshape([1, sh, sw, c]).permute([0, 3, 1, 2]);
    let grid = grid.upsample_bicubic2d([gh, gw], false, None, None);
    // 1 x C x gh x gw -> 1 x gh*gw x C
    grid.permute([0, 2, 3, 1]).reshape([1, gh * gw, c])
}

/// Resizes a full stored `pos_embed` (`1 x (1 + sh*sw) x C`, slot 0 kept) to a
/// `gh x gw` grid, for loading a checkpoint into a model with another input size.
pub fn resize_pos_embed(pos_embed: &Tensor, stored: (i64, i64), target: (i64, i64)) -> Tensor {
    let cls = pos_embed.narrow(1, 0, 1);
    let patches = pos_embed.narrow(1, 1, stored.0 * stored.1);
    Tensor::cat(&[cls, resize_patch_pos_embed(&patches, stored, target)], 1)
}

impl ModuleT for VisionTransformer {
    /// `B x 3 x H x W` → `B x C x Hp x Wp` (16 x 12 for a 256 x 192 input).
    fn forward_t(&self, xs: &Tensor, train: bool) -> Tensor {
        let (x, (gh, gw)) = self.forward_tokens(xs, train);
        let (b, _, c) = x.size3().expect("tokens are B x N x C");
        // B x N x C -> B x C x N -> B x C x Hp x Wp
        x.permute([0, 2, 1]).reshape([b, c, gh, gw]).contiguous()
    }
}

impl Backbone for VisionTransformer {
    fn out_channels(&self) -> i64 {
        self.cfg.embed_dim
    }

    fn input_hw(&self) -> (i64, i64) {
        (self.cfg.img_size[0], self.cfg.img_size[1])
    }
}
