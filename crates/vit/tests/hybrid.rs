//! The hybrid ViT: its tokens are the 1x1 patches of a ResNet trunk's feature map.
use std::collections::HashMap;

use tch::{nn, nn::ModuleT, Device, Kind, Tensor};
use vit::resnet::{Config as ResNetConfig, ResNet};
use vit::vit::{Config, Hybrid, VisionTransformer};
use vit::{Backbone, BackboneConfig, ConfigError};

fn hybrid_of(layers: &[i64], width: i64) -> Option<Hybrid> {
    Some(Hybrid { layers: layers.to_vec(), width })
}

#[test]
fn configs_without_a_hybrid_serialise_as_before() {
    // Hashes of every existing run config rest on this.
    let text = serde_json::to_string(&Config::hamer_vit_h()).unwrap();
    assert!(!text.contains("hybrid"), "{text}");
    let mut c = Config::tiny();
    c.hybrid = hybrid_of(&[3, 4, 6], 16);
    let v = serde_json::to_value(BackboneConfig::Vit(c.clone())).unwrap();
    assert_eq!(v["hybrid"], serde_json::json!({"layers": [3, 4, 6], "width": 16}));
    let back: BackboneConfig = serde_json::from_value(v.clone()).unwrap();
    assert_eq!(back, BackboneConfig::Vit(c));
    let mut extra = v;
    extra["hybrid"]["groups"] = serde_json::json!(2);
    assert!(serde_json::from_value::<BackboneConfig>(extra).is_err());
}

#[test]
fn hybrid_numbers_are_checked() {
    let mut c = Config::tiny();
    c.img_size = [128, 96];
    c.hybrid = hybrid_of(&[3, 4, 6], 16);
    c.validate().unwrap();
    assert_eq!((c.grid_for(128, 96), c.patch_grid()), ((8, 6), (8, 6)));
    // Odd sizes round up at every stride-2 step, like the convolutions.
    assert_eq!(c.grid_for(100, 70), (7, 5));
    for (layers, width, patch, ratio) in [
        (vec![3, 4], 16, 16, 1),        // stride 8 against patch 16
        (vec![3, 4, 6, 3], 16, 16, 1),  // stride 32
        (vec![], 16, 16, 1),            // no stage
        (vec![3, 4, 6, 3, 2], 16, 64, 1), // five stages
        (vec![3, 0, 6], 16, 16, 1),     // an empty stage
        (vec![3, 4, 6], 0, 16, 1),      // no width
        (vec![3, 4, 6], 16, 16, 2),     // ratio 2
    ] {
        let mut bad = c.clone();
        bad.hybrid = hybrid_of(&layers, width);
        bad.patch_size = patch;
        bad.ratio = ratio;
        match bad.validate() {
            Err(ConfigError::Invalid { field, message }) => assert!(field == "hybrid" || field == "patch_size" || field == "img_size", "{layers:?}: {field}: {message}"),
            other => panic!("{layers:?} width {width} patch {patch} ratio {ratio}: expected an error, got {other:?}"),
        }
        let vs = nn::VarStore::new(Device::Cpu);
        assert!(VisionTransformer::new(vs.root(), &bad).is_err());
    }
}

#[test]
fn hybrid_tokens_are_the_projected_resnet_map() {
    // Four stages (stride 32), no blocks and no final norm: the features are exactly
    // proj(resnet(x)) + position embedding, with the ResNet's weights copied in.
    let mut c = Config::tiny();
    c.img_size = [64, 96];
    c.patch_size = 32;
    c.embed_dim = 16;
    c.depth = 0;
    c.last_norm = false;
    c.hybrid = hybrid_of(&[1, 2, 1, 1], 4);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = VisionTransformer::new(vs.root() / "backbone", &c).unwrap();
    let vars = vs.variables();
    assert_eq!(vars["backbone.patch_embed.proj.weight"].size(), vec![16, 4 * 8 * 4, 1, 1]);
    assert_eq!(vars["backbone.patch_embed.backbone.layer2.1.conv2.weight"].size(), vec![8, 8, 3, 3]);
    assert!(vars.contains_key("backbone.patch_embed.backbone.bn1.num_batches_tracked"));
    assert!(!vars.keys().any(|k| k.starts_with("backbone.patch_embed.backbone.fc")));

    let rcfg = ResNetConfig { layers: [1, 2, 1, 1], width: 4, in_chans: 3, img_size: [64, 96], bn_eps: 1e-5, bn_momentum: 0.1 };
    let rvs = nn::VarStore::new(Device::Cpu);
    let resnet = ResNet::new(rvs.root(), &rcfg).unwrap();
    let rvars: HashMap<String, Tensor> = rvs.variables();
    let trunk: Vec<&String> = vars.keys().filter(|k| k.starts_with("backbone.patch_embed.backbone.")).collect();
    assert_eq!(trunk.len(), rvars.len());
    tch::no_grad(|| {
        for (name, src) in &rvars {
            let mut dst = vars[&format!("backbone.patch_embed.backbone.{name}")].shallow_clone();
            // Non-trivial running statistics, so evaluation-mode BatchNorm is exercised.
            let value = if name.ends_with("running_var") { src.rand_like() + 0.5 } else if name.ends_with("running_mean") { src.randn_like() * 0.1 } else { src.shallow_clone() };
            let mut s = src.shallow_clone();
            s.copy_(&value);
            dst.copy_(&value);
        }
    });
    let x = Tensor::randn([2, 3, 64, 96], (Kind::Float, Device::Cpu));
    let got = net.features(&x, false).unwrap();
    assert_eq!(got.size(), vec![2, 16, 2, 3]);
    let map = resnet.forward_t(&x, false);
    let proj = map.conv2d(&vars["backbone.patch_embed.proj.weight"], Some(&vars["backbone.patch_embed.proj.bias"]), [1, 1], [0, 0], [1, 1], 1);
    let pos = vars["backbone.pos_embed"].shallow_clone();
    let pos = pos.narrow(1, 1, 6) + pos.narrow(1, 0, 1);
    let want = proj + pos.reshape([1, 2, 3, 16]).permute([0, 3, 1, 2]);
    let err = (&got - &want).abs().max().double_value(&[]);
    assert!(err < 1e-5, "max |hybrid - proj(resnet)| = {err}");
    // And the trunk takes part in training (BatchNorm batch statistics).
    let train = net.forward_t(&x, true);
    assert!((&train - &got).abs().max().double_value(&[]) > 1e-3);
    assert_eq!((net.out_channels(), net.input_hw()), (16, (64, 96)));
}
