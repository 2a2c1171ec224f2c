//! HaMeR's training mixture over shards in the released layout (the fixture shards, made by
//! the official code's format, copied into every `mix_all` folder).
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use data::hamer_tars::{FilterConfig, TarReader};
use data::loader::{LoaderConfig, Shard};
use data::mixture::{first_labels, stream_batch, Mixture, MixtureError, MixtureStream, StreamLoader, StreamPosition, MIX_ALL};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/hamer_data").join(name)
}

/// A release root with both fixture shards in each of `folders`.
fn release(folders: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for f in folders {
        let d = dir.path().join("dataset_tars").join(f);
        std::fs::create_dir_all(&d).unwrap();
        for s in ["000000.tar", "000001.tar"] {
            std::fs::copy(fixture(&format!("tars/{s}")), d.join(s)).unwrap();
        }
    }
    dir
}

fn all_folders() -> Vec<&'static str> {
    MIX_ALL.iter().map(|d| d.folder).collect()
}

/// The keys of the fixture's hands that pass the filters, with how many such hands each has.
fn fixture_hands() -> HashMap<String, usize> {
    let reader = TarReader::new(&[fixture("tars/{000000..000001}.tar").to_string_lossy().into_owned()], FilterConfig::low1()).unwrap();
    let mut out = HashMap::new();
    for item in reader {
        *out.entry(item.unwrap().key).or_insert(0) += 1;
    }
    out
}

#[test]
fn mix_all_resolves_every_dataset_and_draws_by_its_weights() {
    let root = release(&all_folders());
    let m = Mixture::mix_all(root.path()).unwrap();
    let names: Vec<&str> = m.sources.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, MIX_ALL.iter().map(|d| d.name).collect::<Vec<_>>());
    assert!(m.sources.iter().all(|s| s.shards.len() == 2));
    assert!((m.probabilities().iter().sum::<f64>() - 1.0).abs() < 1e-12);
    // The released sizes add up to the paper's 2.7M crops.
    assert_eq!(MIX_ALL.iter().map(|d| d.samples).sum::<u64>(), 2_720_872);
    assert_eq!(MIX_ALL.iter().map(|d| d.shards).sum::<usize>(), 2_165);

    let hands = fixture_hands();
    let mut stream = MixtureStream::new(&m, 11, &StreamPosition::default()).unwrap();
    let n = 10_000u64;
    let mut counts = vec![0u64; m.sources.len()];
    for _ in 0..n {
        let slot = stream.next_slot().unwrap();
        counts[slot.source] += 1;
        assert!(hands.contains_key(&slot.key), "{} is not a kept fixture hand", slot.key);
    }
    for (d, (&c, p)) in counts.iter().zip(m.probabilities()).enumerate() {
        let share = c as f64 / n as f64;
        let sd = (p * (1.0 - p) / n as f64).sqrt();
        assert!((share - p).abs() < 4.5 * sd, "{}: {share} of draws, weight {p} (sd {sd})", m.sources[d].name);
    }
    let position = stream.position();
    assert_eq!(position.draws, n);
    assert_eq!(position.slots, counts);
    // Every hand of a pass is a slot: over many passes each kept hand appears as often as the
    // others of its dataset (to within the pass in progress).
    let stats = stream.stats();
    let per_pass: u64 = hands.values().map(|&v| v as u64).sum();
    for (s, &c) in stats.iter().zip(&counts) {
        assert_eq!(s.filters.hands_kept, s.filters.hands_read - s.filters.dropped_few_keypoints - s.filters.dropped_reprojection);
        assert!(s.filters.hands_kept >= c && s.filters.hands_kept <= c + per_pass * 2 + 100 * 3, "{}: kept {} for {c} slots", s.name, s.filters.hands_kept);
        assert_eq!(s.skipped, 0);
    }
}

#[test]
fn a_resumed_stream_continues_exactly() {
    let root = release(&["freihand-train", "mtc-train"]);
    let toml = "shuffle_buffer = 7\n[datasets.FREIHAND-TRAIN]\nweight = 0.7\n[datasets.MTC-TRAIN]\nweight = 0.3\n";
    let m = Mixture::from_toml(root.path(), toml, "mix.toml").unwrap();
    let mut full = MixtureStream::new(&m, 3, &StreamPosition::default()).unwrap();
    let slots: Vec<_> = (0..300).map(|_| full.next_slot().unwrap()).collect();
    let mut head = MixtureStream::new(&m, 3, &StreamPosition::default()).unwrap();
    for _ in 0..137 {
        head.next_slot().unwrap();
    }
    let pos = head.position();
    drop(head);
    let mut resumed = MixtureStream::new(&m, 3, &pos).unwrap();
    for (i, want) in slots[137..].iter().enumerate() {
        let got = resumed.next_slot().unwrap();
        assert_eq!((got.source, &got.key, &got.hand), (want.source, &want.key, &want.hand), "slot {}", 137 + i);
    }
    // Another seed draws another sequence.
    let mut other = MixtureStream::new(&m, 4, &StreamPosition::default()).unwrap();
    let other_keys: Vec<(usize, String)> = (0..300).map(|_| other.next_slot().map(|s| (s.source, s.key)).unwrap()).collect();
    assert_ne!(other_keys, slots.iter().map(|s| (s.source, s.key.clone())).collect::<Vec<_>>());
}

#[test]
fn batches_from_the_stream_are_deterministic_and_resume_exactly() {
    let root = release(&["freihand-train", "rhd-train"]);
    let toml = "[datasets.FREIHAND-TRAIN]\nweight = 1\n[datasets.RHD-TRAIN]\nweight = 1\n";
    let m = std::sync::Arc::new(Mixture::from_toml(root.path(), toml, "mix.toml").unwrap());
    let cfg = LoaderConfig { seed: 5, batch_size: 4, crop_size: 32, rescale_factor: 2.0, augment: data::augment::AugmentConfig::hamer() };
    let mut loader = StreamLoader::spawn(m.clone(), cfg.clone(), StreamPosition::default(), 0, 6, 2, Shard::WHOLE);
    let all: Vec<_> = std::iter::from_fn(|| loader.next_batch()).map(Result::unwrap).collect();
    assert_eq!(all.len(), 6);
    let stats = loader.stats.lock().unwrap().clone();
    assert_eq!(stats.len(), 2);
    assert!(stats.iter().all(|s| s.samples_read > 0));
    let (b, p) = &all[5];
    assert_eq!((b.step, b.size, b.images.len()), (5, 4, 4 * 3 * 32 * 32));
    assert_eq!(p.draws, 24);
    assert!(b.images.iter().all(|v| v.is_finite()));
    // Resume after batch 2 from its recorded position.
    let mut resumed = StreamLoader::spawn(m.clone(), cfg.clone(), all[2].1.clone(), 3, 6, 2, Shard::WHOLE);
    for want in &all[3..] {
        assert_eq!(&resumed.next_batch().unwrap().unwrap(), want);
    }
    // The same as making them directly.
    let mut stream = MixtureStream::new(&m, 5, &StreamPosition::default()).unwrap();
    let first = stream_batch(&mut stream, &m, &cfg, 0, Shard::WHOLE).unwrap();
    assert_eq!(first, all[0].0);
    // The parts of a batch made by two ranks' streams are the whole batch, and both streams
    // end at the same position (each draws the whole batch).
    let parts: Vec<(data::loader::Batch, StreamPosition)> = (0..2)
        .map(|rank| {
            let mut s = MixtureStream::new(&m, 5, &StreamPosition::default()).unwrap();
            (stream_batch(&mut s, &m, &cfg, 0, Shard { rank, world: 2 }).unwrap(), s.position())
        })
        .collect();
    assert_eq!([parts[0].0.images.clone(), parts[1].0.images.clone()].concat(), first.images);
    assert_eq!(parts[0].1, parts[1].1);
    assert_eq!(parts[0].1.draws, 4);
    // Labels for the mean parameters: the stream's first hands, images not decoded.
    let labels = first_labels(&m, 5, 4, 2.0).unwrap();
    assert_eq!(labels.len(), 4);
    assert!(labels.iter().all(|s| s.image.width() == 0 && ["FREIHAND-TRAIN", "RHD-TRAIN"].contains(&s.labels.domain.as_str())));
}

#[test]
fn the_data_fraction_keeps_nested_shares_of_samples() {
    let root = release(&["freihand-train"]);
    let base = Mixture::from_toml(root.path(), "shuffle_buffer = 1\n[datasets.FREIHAND-TRAIN]\nweight = 1\n", "mix.toml").unwrap();
    let keys = |fraction: f64| -> (HashSet<String>, u64, u64) {
        let m = Mixture { fraction, ..base.clone() };
        let mut s = MixtureStream::new(&m, 9, &StreamPosition::default()).unwrap();
        let keys: HashSet<String> = (0..200).map(|_| s.next_slot().unwrap().key).collect();
        let st = &s.stats()[0];
        (keys, st.samples_read, st.samples_left_out)
    };
    let (all, _, none_out) = keys(1.0);
    assert_eq!(none_out, 0);
    assert_eq!(all.len(), fixture_hands().len());
    let (half, read, out) = keys(0.5);
    assert!(half.is_subset(&all) && !half.is_empty() && half.len() < all.len(), "{half:?}");
    assert!(out > 0 && out < read);
    let (quarter, ..) = keys(0.25);
    assert!(quarter.is_subset(&half), "{quarter:?} not inside {half:?}");
    // A fraction that leaves a dataset nothing is an error naming it, not a hang.
    let m = Mixture { fraction: 1e-9, ..base };
    let err = MixtureStream::new(&m, 9, &StreamPosition::default()).unwrap().next_slot().unwrap_err();
    assert!(matches!(err, MixtureError::Empty { ref name, .. } if name == "FREIHAND-TRAIN"), "{err}");
}

#[test]
fn broken_shards_and_samples_are_skipped_and_counted() {
    let root = release(&["freihand-train"]);
    let dir = root.path().join("dataset_tars/freihand-train");
    // A truncated copy of a shard, and a shard whose one sample has a pickle of the wrong
    // structure.
    let bytes = std::fs::read(dir.join("000000.tar")).unwrap();
    std::fs::write(dir.join("000002.tar"), &bytes[..bytes.len() / 2 + 100]).unwrap();
    let mut b = tar::Builder::new(std::fs::File::create(dir.join("000003.tar")).unwrap());
    for (name, data) in [("bad/k1.jpg", b"not an image".to_vec()), ("bad/k1.data.pyd", b"\x80\x04K\x05.".to_vec())] {
        let mut h = tar::Header::new_gnu();
        h.set_size(data.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        b.append_data(&mut h, name, &data[..]).unwrap();
    }
    b.finish().unwrap();
    drop(b);
    let m = Mixture::from_toml(root.path(), "shuffle_buffer = 3\n[datasets.FREIHAND-TRAIN]\nweight = 1\n", "mix.toml").unwrap();
    assert_eq!(m.sources[0].shards.len(), 4);
    let mut s = MixtureStream::new(&m, 1, &StreamPosition::default()).unwrap();
    for _ in 0..100 {
        s.next_slot().unwrap();
    }
    let st = &s.stats()[0];
    assert!(st.skipped >= 2, "{st:?}");
    assert!(st.skips.iter().any(|k| k.key == "bad/k1" && k.reason.contains("data.pyd")), "{:?}", st.skips);
    assert!(st.skips.iter().any(|k| k.shard.ends_with("000002.tar") && k.reason.contains("shard ends")), "{:?}", st.skips);
}

#[test]
fn mixture_descriptions_are_checked() {
    let root = release(&["freihand-train", "rhd-train"]);
    let err = Mixture::mix_all(root.path()).unwrap_err().to_string();
    assert!(err.contains("INTERHAND26M-TRAIN (interhand26m-train/*.tar)") && err.contains("folders there: freihand-train, rhd-train"), "{err}");
    let bad = |toml: &str| Mixture::from_toml(root.path(), toml, "mix.toml").unwrap_err().to_string();
    assert!(bad("[datasets.MINE]\nweight = 1\n").contains("dataset MINE: not a mix_all dataset, so it needs `shards`"));
    assert!(bad("[datasets.RHD-TRAIN]\nweight = -1\n").contains("weight -1 is not a positive number"));
    assert!(bad("[datasets.RHD-TRAIN]\nweight = 1\nshards = \"rhd-train/{000000..000004}.tar\"\n").contains("000002.tar does not exist"));
    assert!(bad("[datasets.RHD-TRAIN]\nwieght = 1\n").contains("unknown field"));
    assert!(bad("").contains("datasets"));
    // Custom shards by pattern, relative to the root's dataset_tars/.
    let m = Mixture::from_toml(root.path(), "[datasets.MINE]\nweight = 2\nshards = \"rhd-train/{000000..000001}.tar\"\n[datasets.FREIHAND-TRAIN]\nweight = 1\n", "mix.toml").unwrap();
    assert_eq!(m.sources.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["FREIHAND-TRAIN", "MINE"]);
    assert!((m.probabilities()[1] - 2.0 / 3.0).abs() < 1e-12);
    assert_ne!(m.fingerprint(), Mixture { fraction: 0.25, ..m.clone() }.fingerprint());
}

#[test]
fn an_image_that_does_not_decode_is_counted_and_its_position_filled_from_the_batch() {
    let root = release(&["freihand-train"]);
    let dir = root.path().join("dataset_tars/freihand-train");
    // A shard whose one sample has a valid pickle (a fixture sample's) and a corrupt image.
    let mut archive = tar::Archive::new(std::fs::File::open(dir.join("000000.tar")).unwrap());
    let mut pyd = None;
    for e in archive.entries().unwrap() {
        let mut e = e.unwrap();
        if e.path().unwrap().to_string_lossy().ends_with(".data.pyd") && pyd.is_none() {
            let mut b = Vec::new();
            std::io::Read::read_to_end(&mut e, &mut b).unwrap();
            pyd = Some(b);
        }
    }
    std::fs::remove_file(dir.join("000001.tar")).unwrap();
    let mut b = tar::Builder::new(std::fs::File::create(dir.join("000001.tar")).unwrap());
    for (name, data) in [("bad/k9.jpg", b"\xff\xd8 not a jpeg".to_vec()), ("bad/k9.data.pyd", pyd.unwrap())] {
        let mut h = tar::Header::new_gnu();
        h.set_size(data.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        b.append_data(&mut h, name, &data[..]).unwrap();
    }
    b.finish().unwrap();
    drop(b);
    let m = Mixture::from_toml(root.path(), "shuffle_buffer = 1\n[datasets.FREIHAND-TRAIN]\nweight = 1\n", "mix.toml").unwrap();
    let cfg = LoaderConfig { seed: 2, batch_size: 8, crop_size: 32, rescale_factor: 2.0, augment: data::augment::AugmentConfig::none() };
    let mut stream = MixtureStream::new(&m, 2, &StreamPosition::default()).unwrap();
    for step in 0..6 {
        let batch = stream_batch(&mut stream, &m, &cfg, step, Shard::WHOLE).unwrap();
        assert_eq!(batch.size, 8);
    }
    // Exactly batch_size draws per batch, whatever failed.
    assert_eq!(stream.position().draws, 48);
    let st = &stream.stats()[0];
    assert!(st.skips.iter().any(|k| k.key == "bad/k9" && k.reason.starts_with("image:")), "{:?}", st.skips);
}
