//! HaMeR's training start, the ViTPose backbone (`vitpose_backbone.pth`, a torch checkpoint
//! whose `state_dict` holds the ViT's tensors without the `backbone.` prefix), converted by
//! `xtask/scripts/convert_vitpose.py` (what `cargo xtask convert-vitpose` runs) and loaded
//! strictly into the model's backbone by `backbone_init`. The checkpoint is faked in the test
//! with ViTPose's key layout and the shapes of a small ViT of the same structure (the vit_h
//! names and shapes themselves are checked against the official model in
//! `crates/heads/tests/full_keys.rs`).

use std::path::{Path, PathBuf};
use std::process::Command;

use hamer::model::{Config, Hamer};
use hamer::train::{load_backbone, BackboneInit};
use tch::Device;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    let p = root().join(".venv/bin/python");
    assert!(p.exists(), "{} is missing: run `cargo xtask setup`", p.display());
    p
}

/// Writes a fake `vitpose_backbone.pth` with the given `(name, shape)` tensors (seeded
/// random values) and `extra` Python code run before saving (to edit `sd`).
fn fake_pth(dir: &Path, name: &str, tensors: &[(String, Vec<i64>)], extra: &str) -> PathBuf {
    let spec = dir.join(format!("{name}.json"));
    std::fs::write(&spec, serde_json::to_string(tensors).unwrap()).unwrap();
    let pth = dir.join(format!("{name}.pth"));
    let code = format!(
        "import json, torch\ntorch.manual_seed(0)\nsd = {{n: torch.randn(*s) for n, s in json.load(open({spec:?}))}}\n{extra}\ntorch.save({{'state_dict': sd, 'meta': {{'arch': 'vitpose'}}}}, {pth:?})\n",
        spec = spec.to_str().unwrap(),
        pth = pth.to_str().unwrap()
    );
    let out = Command::new(python()).arg("-c").arg(code).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    pth
}

fn convert(pth: &Path, out: &Path) -> std::process::Output {
    Command::new(python()).arg(root().join("xtask/scripts/convert_vitpose.py")).arg("--pth").arg(pth).arg("--out").arg(out).output().unwrap()
}

#[test]
fn a_vitpose_checkpoint_converts_and_loads_strictly_into_the_backbone() {
    let dir = tempfile::tempdir().unwrap();
    let model = Hamer::new(&Config::tiny(), &mano::ManoModel::builtin(mano::Side::Right), Device::Cpu).unwrap();
    let mut backbone: Vec<(String, Vec<i64>)> = model
        .var_store()
        .variables()
        .into_iter()
        .filter_map(|(n, t)| n.strip_prefix("backbone.").map(|s| (s.to_string(), t.size())))
        .collect();
    backbone.sort();
    assert!(backbone.iter().any(|(n, _)| n == "patch_embed.proj.weight") && backbone.iter().any(|(n, _)| n.starts_with("blocks.0.attn.qkv")));

    let pth = fake_pth(dir.path(), "vitpose", &backbone, "");
    let out = dir.path().join("vitpose.safetensors");
    let r = convert(&pth, &out);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    load_backbone(&model, &BackboneInit::File(out.clone())).unwrap();
    let bytes = std::fs::read(&out).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.len(), backbone.len());
    let variables = model.var_store().variables();
    for (name, _) in &backbone {
        let key = format!("backbone.{name}");
        let view = st.tensor(&key).unwrap();
        let want: Vec<f32> = view.data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
        let got: Vec<f32> = Vec::try_from(variables[&key].flatten(0, -1)).unwrap();
        assert_eq!(got, want, "{key} was not copied");
    }

    // Strict: a missing backbone tensor and an unexpected one are errors naming them.
    let missing = fake_pth(dir.path(), "missing", &backbone, "del sd['last_norm.weight']");
    let out = dir.path().join("missing.safetensors");
    assert!(convert(&missing, &out).status.success());
    let e = load_backbone(&model, &BackboneInit::File(out)).unwrap_err().to_string();
    assert!(e.contains("last_norm.weight"), "{e}");
    let extra = fake_pth(dir.path(), "extra", &backbone, "sd['blocks.99.attn.qkv.weight'] = torch.zeros(3, 3)");
    let out = dir.path().join("extra.safetensors");
    assert!(convert(&extra, &out).status.success());
    let e = load_backbone(&model, &BackboneInit::File(out)).unwrap_err().to_string();
    assert!(e.contains("blocks.99.attn.qkv.weight") && e.contains("not variables"), "{e}");
    let wrong = fake_pth(dir.path(), "wrong", &backbone, "sd['pos_embed'] = torch.zeros(1, 2, 3)");
    let out = dir.path().join("wrong.safetensors");
    assert!(convert(&wrong, &out).status.success());
    let e = load_backbone(&model, &BackboneInit::File(out)).unwrap_err().to_string();
    assert!(e.contains("pos_embed") && e.contains("shape"), "{e}");

    // Bad checkpoints: no state_dict, and a pickle that would run code (refused by
    // weights_only loading); neither writes a file.
    let code = format!(
        "import torch, pickle, os\ntorch.save({{'model': {{}}}}, {a:?})\nclass Evil:\n    def __reduce__(self):\n        return (os.system, ('true',))\npickle.dump(Evil(), open({b:?}, 'wb'))\n",
        a = dir.path().join("nostate.pth").to_str().unwrap(),
        b = dir.path().join("evil.pth").to_str().unwrap()
    );
    assert!(Command::new(python()).arg("-c").arg(code).status().unwrap().success());
    for (name, needle) in [("nostate", "state_dict"), ("evil", "cannot be read")] {
        let out = dir.path().join(format!("{name}.safetensors"));
        let r = convert(&dir.path().join(format!("{name}.pth")), &out);
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && stderr.contains(needle), "{name}: {stderr}");
        assert!(!out.exists(), "{name}: a file was written");
    }
}
