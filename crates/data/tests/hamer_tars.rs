//! HaMeR's training shards read as the official loader reads them: the fixture's two tars
//! (made in the released layout and run through geopavlakos/hamer's own loader, evaluation
//! mode, `low1` filters + `BETAS_REG`) give the same sequence of hands, crops, masks,
//! keypoints, boxes and MANO labels; bad shards and samples are skipped and counted.

use std::path::PathBuf;

use data::hamer_tars::{self, expand_braces, FilterConfig, FilterCounts, TarItem, TarReader};
use safetensors::SafeTensors;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data").join(name)
}

fn tensor(st: &SafeTensors, key: &str) -> Vec<f32> {
    let t = st.tensor(key).unwrap_or_else(|_| panic!("missing {key}"));
    t.data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn read_fixture() -> (Vec<TarItem>, FilterCounts, Vec<hamer_tars::Skip>) {
    let pattern = fixture("tars/{000000..000001}.tar").display().to_string();
    let mut reader = TarReader::new(&[pattern], FilterConfig::low1()).unwrap();
    let items: Vec<TarItem> = reader.by_ref().collect::<Result<_, _>>().unwrap();
    (items, reader.counts.clone(), reader.skips.clone())
}

#[test]
fn fixture_shards_read_as_the_official_loader() {
    let expected_json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture("expected.json")).unwrap()).unwrap();
    let bytes = std::fs::read(fixture("expected.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let (items, counts, skips) = read_fixture();
    assert!(skips.is_empty(), "{skips:?}");
    let keys: Vec<&str> = expected_json["tar_items"].as_array().unwrap().iter().map(|i| i["key"].as_str().unwrap()).collect();
    assert_eq!(items.iter().map(|i| i.key.as_str()).collect::<Vec<_>>(), keys, "the same hands in the same order");
    assert_eq!(counts.hands_read, expected_json["hands_written"].as_u64().unwrap());
    assert_eq!(counts.hands_kept as usize, keys.len());
    assert_eq!(counts.dropped_few_keypoints + counts.dropped_reprojection, counts.hands_read - counts.hands_kept);
    assert!(counts.dropped_few_keypoints > 0 && counts.dropped_reprojection > 0, "{counts:?}");
    let (mut worst_png, mut worst_jpg, mut worst_label) = (0f32, 0f32, 0f32);
    let (mut worst_png_count, mut worst_mask) = (0usize, 0usize);
    let mut png_keys = Vec::new();
    for shard in ["tars/000000.tar", "tars/000001.tar"] {
        let mut archive = tar::Archive::new(std::fs::File::open(fixture(shard)).unwrap());
        for entry in archive.entries().unwrap() {
            let name = entry.unwrap().path().unwrap().to_string_lossy().into_owned();
            if let Some(key) = name.strip_suffix(".png") {
                png_keys.push(key.to_string());
            }
        }
    }
    assert!(!png_keys.is_empty());
    for (i, item) in items.iter().enumerate() {
        let k = |name: &str| format!("tar.{i}.{name}");
        let want_img = tensor(&st, &k("img"));
        let d_img = max_diff(&item.img, &want_img);
        // One 8-bit level after normalisation (the smallest std, 0.224).
        let level = 1.0 / (255.0 * 0.224) + 1e-5;
        let img_off = item.img.iter().zip(&want_img).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
        let want_mask = tensor(&st, &k("mask"));
        let d_mask = max_diff(&item.mask, &want_mask);
        let mask_off = item.mask.iter().zip(&want_mask).filter(|(a, b)| (*a - *b).abs() > 1e-6).count();
        let flat2: Vec<f32> = item.keypoints_2d.iter().flatten().copied().collect();
        let flat3: Vec<f32> = item.keypoints_3d.iter().flatten().copied().collect();
        let labels = [
            max_diff(&flat2, &tensor(&st, &k("keypoints_2d"))),
            max_diff(&flat3, &tensor(&st, &k("keypoints_3d"))),
            max_diff(&item.box_center, &tensor(&st, &k("box_center"))),
            max_diff(&[item.box_size], &tensor(&st, &k("box_size"))),
            max_diff(&item.global_orient, &tensor(&st, &k("mano.global_orient"))),
            max_diff(&item.hand_pose, &tensor(&st, &k("mano.hand_pose"))),
            max_diff(&item.betas, &tensor(&st, &k("mano.betas"))),
            max_diff(&item.has_mano[..1], &tensor(&st, &k("has_mano.global_orient"))),
            max_diff(&item.has_mano[1..2], &tensor(&st, &k("has_mano.hand_pose"))),
            max_diff(&item.has_mano[2..], &tensor(&st, &k("has_mano.betas"))),
        ];
        let d_label = labels.iter().copied().fold(0.0, f32::max);
        eprintln!("item {i} ({}): img {d_img:.2e} ({img_off} values off), mask {d_mask:.2e} ({mask_off} off), labels {d_label:.1e}", item.key);
        assert!(d_label < 1e-5, "item {i} ({}): labels off by {labels:?}", item.key);
        // The mask channel is warped from exact 0/255 values: it differs only where a source
        // coordinate's float32 rounding differs from OpenCV's (see the crate docs), by one
        // level, on at most 0.1 % of the pixels.
        assert!(d_mask <= 1.0 / 255.0 + 1e-6 && mask_off <= 65, "item {i} ({}): mask off by {d_mask} at {mask_off} pixels", item.key);
        worst_mask = worst_mask.max(mask_off);
        worst_label = worst_label.max(d_label);
        // PNG pixels are lossless: the crop is OpenCV's to float rounding. JPEG samples were
        // decoded by PIL (libjpeg) for the reference and by the `image` crate here; the two
        // decoders differ by a level or two per pixel, i.e. up to 2/(255·0.224) ≈ 0.035 after
        // normalisation, a few levels more where warp rounding meets it.
        if png_keys.contains(&item.key) {
            assert!(d_img <= level && img_off <= 3 * 65, "item {i} ({}): png crop off by {d_img} at {img_off} values", item.key);
            worst_png_count = worst_png_count.max(img_off);
            worst_png = worst_png.max(d_img);
        } else {
            assert!(d_img < 0.2, "item {i} ({}): jpg crop off by {d_img}", item.key);
            worst_jpg = worst_jpg.max(d_img);
        }
    }
    eprintln!(
        "worst: png crops {worst_png:.2e} ({worst_png_count} values of 196608), jpg crops {worst_jpg:.2e}, masks {worst_mask} pixels of 65536 one level off, labels {worst_label:.2e}"
    );
}

#[test]
fn brace_patterns_expand_as_braceexpand() {
    assert_eq!(expand_braces("a/{000000..000002}.tar").unwrap(), ["a/000000.tar", "a/000001.tar", "a/000002.tar"]);
    assert_eq!(expand_braces("{x,y}-{8..10}").unwrap(), ["x-8", "x-9", "x-10", "y-8", "y-9", "y-10"]);
    assert_eq!(expand_braces("plain.tar").unwrap(), ["plain.tar"]);
    assert!(expand_braces("a{0..").is_err());
    assert!(expand_braces("a{3..1}").is_err());
    assert!(expand_braces("a}").is_err());
}

/// A tar with the given members, written with the `tar` crate.
fn write_tar(path: &std::path::Path, members: &[(&str, Vec<u8>)]) {
    let mut builder = tar::Builder::new(std::fs::File::create(path).unwrap());
    for (name, bytes) in members {
        let mut header = tar::Header::new_gnu();
        header.set_size(bytes.len() as u64);
        header.set_mode(0o644);
        header.set_cksum();
        builder.append_data(&mut header, name, &bytes[..]).unwrap();
    }
    builder.finish().unwrap();
}

/// The members of the fixture's first shard, by name.
fn fixture_members() -> Vec<(String, Vec<u8>)> {
    let mut archive = tar::Archive::new(std::fs::File::open(fixture("tars/000000.tar")).unwrap());
    archive
        .entries()
        .unwrap()
        .map(|e| {
            let mut e = e.unwrap();
            let name = e.path().unwrap().to_string_lossy().into_owned();
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut e, &mut bytes).unwrap();
            (name, bytes)
        })
        .collect()
}

#[test]
fn bad_shards_and_samples_are_skipped_and_counted_with_their_key() {
    let dir = tempfile::tempdir().unwrap();
    let members = fixture_members();
    let get = |n: &str| members.iter().find(|(m, _)| m == n).unwrap().1.clone();
    // A pickle that names os.system: refused, nothing executed.
    let evil = b"\x80\x02cos\nsystem\nq\x00X\x05\x00\x00\x00touchq\x01\x85q\x02Rq\x03.".to_vec();
    let wrong = b"\x80\x02}q\x00X\x01\x00\x00\x00aq\x01K\x01s.".to_vec(); // {'a': 1}: not a list
    let good = dir.path().join("good.tar");
    write_tar(
        &good,
        &[
            ("ok_0.png", get("s0_000.png")),
            ("ok_0.data.pyd", get("s0_000.data.pyd")),
            ("nopickle_0.png", get("s0_000.png")),
            ("evil_0.png", get("s0_000.png")),
            ("evil_0.data.pyd", evil),
            ("wrong_0.png", get("s0_000.png")),
            ("wrong_0.data.pyd", wrong),
            ("noimage_0.data.pyd", get("s0_000.data.pyd")),
            ("ok_1.png", get("s0_002.png")),
            ("ok_1.data.pyd", get("s0_002.data.pyd")),
        ],
    );
    // A shard cut in the middle of a member.
    let full = std::fs::read(fixture("tars/000000.tar")).unwrap();
    let truncated = dir.path().join("truncated.tar");
    std::fs::write(&truncated, &full[..full.len() / 2]).unwrap();
    let patterns = [good.display().to_string(), truncated.display().to_string()];
    let mut reader = TarReader::new(&patterns, FilterConfig::low1()).unwrap();
    let items: Vec<TarItem> = reader.by_ref().collect::<Result<_, _>>().unwrap();
    let keys: Vec<&str> = items.iter().map(|i| i.key.as_str()).collect();
    assert!(keys.starts_with(&["ok_0"]) && keys.contains(&"ok_1"), "{keys:?}");
    let reasons: Vec<(String, String)> = reader.skips.iter().map(|s| (s.key.clone(), s.reason.clone())).collect();
    let reason = |key: &str| reasons.iter().find(|(k, _)| k == key).map(|(_, r)| r.clone()).unwrap_or_else(|| panic!("no skip for {key}: {reasons:?}"));
    assert!(reason("nopickle_0").contains("no data.pyd"), "{reasons:?}");
    assert!(reason("evil_0").contains("os") && reason("evil_0").contains("system"), "{reasons:?}");
    assert!(reason("wrong_0").contains("expected a list"), "{reasons:?}");
    assert!(reason("noimage_0").contains("no jpg, jpeg or png"), "{reasons:?}");
    assert!(reader.skips.iter().any(|s| s.shard == truncated && s.reason.contains("shard ends")), "{reasons:?}");
    // The truncated shard's complete samples before the cut are still read.
    assert!(keys.iter().any(|k| k.starts_with("s0_")), "{keys:?}");

    // A missing shard is an error that stops the reader, naming the file.
    let mut reader = TarReader::new(&[dir.path().join("missing.tar").display().to_string()], FilterConfig::low1()).unwrap();
    let err = reader.next().unwrap().unwrap_err().to_string();
    assert!(err.contains("missing.tar"), "{err}");
}

#[test]
fn each_filter_does_what_low1_says() {
    use data::hamer_tars::{betas_for_regularisation, enough_keypoints, parse_hands, poses_betas_simultaneous, reprojection_ok, suppress_bad_betas, suppress_bad_keypoints};
    let members = fixture_members();
    let bytes = &members.iter().find(|(m, _)| m == "s0_000.data.pyd").unwrap().1;
    let hand = parse_hands(bytes).unwrap().remove(0);
    assert_eq!(hand.reprojection_loss, Some(796.2324996323555));
    let mut h = hand.clone();
    h.keypoints_2d[3][2] = 0.29;
    h.keypoints_2d[4][2] = 0.3;
    assert!(suppress_bad_keypoints(&mut h, 0.3));
    assert_eq!((h.keypoints_2d[3][2], h.keypoints_2d[4][2]), (0.0, 0.3));
    let mut h = hand.clone();
    (h.has_betas, h.betas[7]) = (1.0, -3.5);
    assert!(suppress_bad_betas(&mut h, 3.0) && h.has_betas == 0.0);
    (h.has_betas, h.betas[7]) = (1.0, 3.0);
    assert!(!suppress_bad_betas(&mut h, 3.0) && h.has_betas == 1.0);
    (h.has_hand_pose, h.has_betas) = (1.0, 0.0);
    assert!(poses_betas_simultaneous(&mut h) && (h.has_hand_pose, h.has_betas) == (0.0, 0.0));
    for (k, kp) in h.keypoints_2d.iter_mut().enumerate() {
        kp[2] = if k < 5 { 1.0 } else { 0.0 };
    }
    assert!(enough_keypoints(&h, 4, 0.0));
    h.keypoints_2d[4][2] = 0.0;
    assert!(!enough_keypoints(&h, 4, 0.0));
    h.reprojection_loss = Some(31000.0);
    assert!(!reprojection_ok(&h, 31000.0));
    h.reprojection_loss = None;
    assert!(reprojection_ok(&h, 31000.0));
    (h.has_betas, h.betas[0]) = (0.0, 0.7);
    assert!(betas_for_regularisation(&mut h) && h.has_betas == 1.0 && h.betas.iter().all(|b| *b == 0.0));
}

#[test]
fn evaluation_npz_items_at_both_rescale_factors() {
    use data::hamer_eval::EvalFile;
    let bytes = std::fs::read(fixture("expected.safetensors")).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let file = EvalFile::open(fixture("eval.npz"), fixture("eval_images")).unwrap();
    assert_eq!(file.len(), 6);
    for (rf, prefix) in [(2.0f32, "npz_rf2"), (-1.0, "npz_rf-1")] {
        let (mut worst_img, mut worst_label, mut off_total) = (0f32, 0f32, 0usize);
        for j in 0..file.len() {
            let item = file.item(j, rf).unwrap();
            let k = |name: &str| format!("{prefix}.{j}.{name}");
            let want = tensor(&st, &k("img"));
            let d_img = max_diff(&item.img, &want);
            off_total += item.img.iter().zip(&want).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
            let flat2: Vec<f32> = item.keypoints_2d.iter().flatten().copied().collect();
            let flat3: Vec<f32> = item.keypoints_3d.iter().flatten().copied().collect();
            let d_label = [
                max_diff(&flat2, &tensor(&st, &k("keypoints_2d"))),
                max_diff(&flat3, &tensor(&st, &k("keypoints_3d"))),
                max_diff(&item.box_center, &tensor(&st, &k("box_center"))),
                max_diff(&[item.box_size], &tensor(&st, &k("box_size"))),
            ]
            .into_iter()
            .fold(0.0, f32::max);
            assert!(d_label < 1e-5, "{prefix} entry {j}: labels off by {d_label}");
            // PNG images: OpenCV's crop to float rounding.
            assert!(d_img < 1e-4, "{prefix} entry {j}: crop off by {d_img}");
            worst_img = worst_img.max(d_img);
            worst_label = worst_label.max(d_label);
        }
        eprintln!("{prefix}: crops within {worst_img:.2e} ({off_total} values of {} off), labels {worst_label:.2e}", 6 * 196608);
        assert_eq!(off_total, 0, "{prefix}: {off_total} values off");
    }
    // A file without `center` is refused, naming the key.
    let dir = tempfile::tempdir().unwrap();
    let mut zip = zip::ZipArchive::new(std::fs::File::open(fixture("eval.npz")).unwrap()).unwrap();
    let out = dir.path().join("no_center.npz");
    let mut writer = zip::ZipWriter::new(std::fs::File::create(&out).unwrap());
    for i in 0..zip.len() {
        let entry = zip.by_index(i).unwrap();
        if entry.name() != "center.npy" {
            writer.raw_copy_file(entry).unwrap();
        }
    }
    writer.finish().unwrap();
    let err = EvalFile::open(&out, fixture("eval_images")).unwrap_err().to_string();
    assert!(err.contains("missing key `center`") && err.contains("no_center.npz"), "{err}");
}

#[test]
fn synthetic_samples_write_as_shards_that_python_and_the_reader_load() {
    use data::hamer_tars::{parse_hands, record_from_labels, write_shard};
    use data::synth::{HandModels, SynthConfig, World};
    let dir = tempfile::tempdir().unwrap();
    let world = World::new(SynthConfig::training(7, 6, 96), HandModels::builtin().unwrap()).unwrap();
    let samples: Vec<_> = world.generate(0..6).unwrap().into_iter().enumerate().map(|(i, s)| (format!("synth_{i:04}"), s.image, vec![record_from_labels(&s.labels)])).collect();
    let shard = dir.path().join("000000.tar");
    write_shard(&shard, &samples).unwrap();

    // The pickles are the released files' structure, for Python and numpy.
    let python = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    assert!(python.exists(), "{} is missing: run `cargo xtask setup`", python.display());
    let code = format!(
        r#"
import io, json, pickle, struct, tarfile, numpy as np
out = []
with tarfile.open({shard:?}) as t:
    for m in t.getmembers():
        data = t.extractfile(m).read()
        if m.name.endswith('.data.pyd'):
            hands = pickle.loads(data)
            h = hands[0]
            out.append({{'name': m.name, 'hands': len(hands), 'kp2': [str(h['keypoints_2d'].dtype), list(h['keypoints_2d'].shape)],
                         'kp3': list(h['keypoints_3d'].shape), 'pose': list(h['hand_pose'].shape), 'right': [str(h['right'].dtype), h['right'].ndim, float(h['right'])],
                         'has_betas': float(h['has_betas']), 'center': h['center'].tolist()}})
        else:
            assert data[:8] == b'\x89PNG\r\n\x1a\n', m.name
            out.append({{'name': m.name, 'size': list(struct.unpack('>II', data[16:24]))}})
print(json.dumps(out))
"#,
        shard = shard.to_str().unwrap()
    );
    let r = std::process::Command::new(&python).arg("-c").arg(code).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let listing: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let listing = listing.as_array().unwrap();
    assert_eq!(listing.len(), 12);
    for (i, (key, image, hands)) in samples.iter().enumerate() {
        assert_eq!(listing[2 * i]["name"], format!("{key}.png"));
        assert_eq!(listing[2 * i]["size"], serde_json::json!([image.width(), image.height()]));
        let h = &listing[2 * i + 1];
        assert_eq!((h["hands"].as_u64(), &h["kp2"], &h["kp3"], &h["pose"]), (Some(1), &serde_json::json!(["float32", [21, 3]]), &serde_json::json!([21, 4]), &serde_json::json!([48])));
        assert_eq!(h["right"], serde_json::json!(["float64", 0, hands[0].right]));
        assert_eq!(h["center"], serde_json::json!([hands[0].center[0], hands[0].center[1]]));
    }

    // Our reader reads them back: the records exactly, and as items through the filters.
    let mut archive = tar::Archive::new(std::fs::File::open(&shard).unwrap());
    let mut records = Vec::new();
    for e in archive.entries().unwrap() {
        let mut e = e.unwrap();
        if e.path().unwrap().to_string_lossy().ends_with(".data.pyd") {
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut e, &mut bytes).unwrap();
            records.push(parse_hands(&bytes).unwrap().remove(0));
        }
    }
    assert_eq!(records, samples.iter().map(|s| s.2[0].clone()).collect::<Vec<_>>());
    let mut reader = TarReader::new(&[shard.display().to_string()], FilterConfig::low1()).unwrap();
    let items: Vec<TarItem> = reader.by_ref().collect::<Result<_, _>>().unwrap();
    assert!(reader.skips.is_empty(), "{:?}", reader.skips);
    assert_eq!(reader.counts.hands_read, 6);
    assert_eq!(items.len() as u64, reader.counts.hands_kept);
    for item in &items {
        let i: usize = item.key.trim_start_matches("synth_").parse().unwrap();
        assert_eq!(item.box_center, samples[i].2[0].center);
    }
}
