//! numpy object arrays (dtype `'O'`), as HaMeR's training data stores `extra_info`: the
//! committed fixtures of `tests/fixtures/object_arrays/` (written by `make_fixtures.py` there
//! with numpy 2.4.6: a mixed pickle in protocols 2 and 4, and two `.data.pyd` members of
//! HaMeR's training-data layout with what Python's pickle loads from them), and tiny pickles
//! written by CPython 3.11 + numpy 2.4.6 (the Python expression above each constant), patched
//! into malformed or hostile variants that must give a specific error.

use std::path::PathBuf;

use pickle::{parse, ObjectArray, PickleError, ScalarKind, Value};

/// `pickle.dumps(np.array([1, 'two', None], dtype=object), protocol=4)`
const OBJ_P4: &[u8] = b"\x80\x04\x95\x93\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x03\x85\x94h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02O8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01|\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?t\x94b\x89]\x94(K\x01\x8c\x03two\x94Net\x94b.";
/// `pickle.dumps(np.array([1, 2], dtype=np.int64), protocol=4)`
const I8_P4: &[u8] = b"\x80\x04\x95\x99\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x02\x85\x94h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02i8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x10\x01\x00\x00\x00\x00\x00\x00\x00\x02\x00\x00\x00\x00\x00\x00\x00\x94t\x94b.";
/// `pickle.dumps(np.array([Evil()], dtype=object), protocol=4)` with
/// `Evil.__reduce__ = lambda self: (os.system, ('echo pwned',))`
const OBJ_EVIL: &[u8] = b"\x80\x04\x95\xad\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x01\x85\x94h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02O8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01|\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?t\x94b\x89]\x94\x8c\x05posix\x94\x8c\x06system\x94\x93\x94\x8c\x0aecho pwned\x94\x85\x94R\x94at\x94b.";
/// `a = np.empty(1, dtype=object); a[0] = a; pickle.dumps(a, protocol=4)`
const OBJ_SELF: &[u8] = b"\x80\x04\x95\x8b\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x01\x85\x94h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02O8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01|\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK?t\x94b\x89]\x94h\x09at\x94b.";
/// `pickle.dumps(np.float64(3.5), protocol=4)`
const F8_SCALAR: &[u8] = b"\x80\x04\x95j\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x06scalar\x94\x93\x94\x8c\x05numpy\x94\x8c\x05dtype\x94\x93\x94\x8c\x02f8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94bC\x08\x00\x00\x00\x00\x00\x00\x0c@\x94\x86\x94R\x94.";

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/object_arrays")
        .join(name)
}

fn load(name: &str) -> Value {
    let bytes =
        std::fs::read(fixture_path(name)).unwrap_or_else(|e| panic!("reading fixture {name}: {e}"));
    parse(&bytes).unwrap_or_else(|e| panic!("parsing {name}: {e}"))
}

fn s(text: &str) -> Value {
    Value::Str(text.to_owned())
}

fn array(value: Option<&Value>) -> &pickle::NdArray {
    match value {
        Some(Value::Array(a)) => a,
        other => panic!(
            "expected an ndarray, found {:?}",
            other.map(Value::type_name)
        ),
    }
}

fn object_array(value: Option<&Value>) -> &ObjectArray {
    match value {
        Some(Value::ObjectArray(a)) => a,
        other => panic!(
            "expected an object array, found {:?}",
            other.map(Value::type_name)
        ),
    }
}

/// Replaces the single occurrence of `from` in `bytes`.
fn patch(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let at = bytes
        .windows(from.len())
        .position(|w| w == from)
        .expect("pattern present");
    assert!(
        bytes[at + 1..].windows(from.len()).all(|w| w != from),
        "pattern is unique"
    );
    [&bytes[..at], to, &bytes[at + from.len()..]].concat()
}

/// `bytes` (protocol 4) without its FRAME, which is optional, so that patches may change the
/// length.
fn unframed(bytes: &[u8]) -> Vec<u8> {
    assert_eq!(bytes[2], 0x95, "protocol 4 pickle with one frame");
    [&bytes[..2], &bytes[11..]].concat()
}

fn bad_array_detail(bytes: &[u8]) -> String {
    match parse(bytes) {
        Err(PickleError::BadArray { detail, .. }) => detail,
        other => panic!("expected a BadArray error, found {other:?}"),
    }
}

#[test]
fn mixed_fixture_decodes_exactly_in_protocols_2_and_4() {
    let p2 = load("mixed_p2.pkl");
    let p4 = load("mixed_p4.pkl");
    assert_eq!(p2, p4, "both protocols decode to the same tree");
    for (name, value) in [("protocol 2", &p2), ("protocol 4", &p4)] {
        let Value::List(items) = value else {
            panic!("{name}: top level is {}", value.type_name())
        };
        assert_eq!(items.len(), 1, "{name}");
        let sample = &items[0];

        // 'a': np.array({'reprojection_loss': 796.2324996323555}, dtype=object)
        let a = object_array(sample.get("a"));
        assert_eq!(a.shape, Vec::<usize>::new(), "{name}");
        let loss = Value::Dict(vec![(
            s("reprojection_loss"),
            Value::Float(796.232_499_632_355_5),
        )]);
        assert_eq!(a.items, vec![loss.clone()], "{name}");
        assert_eq!(a.item(), Some(&loss), "{name}");
        assert_eq!(
            a.item().and_then(|d| d.get("reprojection_loss")),
            Some(&Value::Float(796.232_499_632_355_5)),
            "{name}"
        );

        // 'b': np.zeros((2, 3), np.float32)
        let b = array(sample.get("b"));
        assert_eq!(b.shape, [2, 3], "{name}");
        assert_eq!(b.dtype.kind, ScalarKind::F32, "{name}");
        assert_eq!(b.to_f64(), [0.0; 6], "{name}");

        // 'c': np.array(1.0)
        let c = array(sample.get("c"));
        assert_eq!(c.shape, Vec::<usize>::new(), "{name}");
        assert_eq!(c.dtype.kind, ScalarKind::F64, "{name}");
        assert_eq!(c.to_f64(), [1.0], "{name}");

        // 'd': np.array([[None, 3], ['x', np.array([1.5, -2.0], np.float32)]], dtype=object)
        let d = object_array(sample.get("d"));
        assert_eq!(d.shape, [2, 2], "{name}");
        assert_eq!(d.items.len(), 4, "{name}");
        assert_eq!(d.items[..3], [Value::None, Value::Int(3), s("x")], "{name}");
        let inner = array(d.items.get(3));
        assert_eq!(inner.shape, [2], "{name}");
        assert_eq!(inner.dtype.kind, ScalarKind::F32, "{name}");
        assert_eq!(inner.to_f64(), [1.5, -2.0], "{name}");
        assert_eq!(d.item(), None, "{name}: four elements have no single item");

        // 'e': np.asfortranarray(np.array([[1, 2, 3], [4, 5, 6]], dtype=object)): C order.
        let e = object_array(sample.get("e"));
        assert_eq!(e.shape, [2, 3], "{name}");
        assert_eq!(
            e.items,
            (1..=6).map(Value::Int).collect::<Vec<_>>(),
            "{name}"
        );

        // 'f': np.empty((0,), dtype=object)
        let f = object_array(sample.get("f"));
        assert_eq!(f.shape, [0], "{name}");
        assert!(f.items.is_empty(), "{name}");
        assert_eq!(f.item(), None, "{name}");
        assert_eq!(
            Value::ObjectArray(f.clone()).type_name(),
            "numpy object array"
        );
    }
}

struct Npz(npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>);

impl Npz {
    fn open() -> Self {
        Npz(
            npyz::npz::NpzArchive::open(fixture_path("hamer_expected.npz"))
                .expect("opening hamer_expected.npz"),
        )
    }

    fn read<T: npyz::Deserialize>(&mut self, key: &str) -> Option<(Vec<usize>, Vec<T>)> {
        let npy = self.0.by_name(key).expect("reading npz")?;
        let shape = npy.shape().iter().map(|&d| d as usize).collect();
        Some((shape, npy.into_vec::<T>().expect("decoding npz entry")))
    }
}

/// The float32 arrays of every hand, with their shapes.
const HAND_F32: [(&str, &[usize]); 6] = [
    ("keypoints_2d", &[21, 3]),
    ("keypoints_3d", &[21, 4]),
    ("center", &[2]),
    ("scale", &[2]),
    ("hand_pose", &[48]),
    ("betas", &[10]),
];
/// A hand's `extra_info`: the reprojection loss in `fitting_loss`, and `detection_npz_idx`
/// where the sample has masks.
type Hand = (f64, Option<i64>);

/// The 0-d float64 flags of every hand.
const HAND_F64: [&str; 3] = ["right", "has_hand_pose", "has_betas"];

#[test]
fn hamer_data_pyd_files_decode_like_python() {
    let mut npz = Npz::open();
    // Per file: the number of hands, each hand's reprojection loss and detection index.
    let files: [(&str, &[Hand]); 2] = [
        ("s0_000.data.pyd", &[(796.232_499_632_355_5, None)]),
        (
            "s0_001.data.pyd",
            &[
                (1_253.632_513_719_287, Some(0)),
                (1_207.311_567_422_189_5, Some(1)),
            ],
        ),
    ];
    for (file, hands) in files {
        let value = load(&format!("hamer_{file}"));
        let Value::List(items) = &value else {
            panic!("{file}: top level is {}", value.type_name())
        };
        assert_eq!(items.len(), hands.len(), "{file}");
        for (i, (hand, &(loss, detection))) in items.iter().zip(hands).enumerate() {
            let Value::Dict(pairs) = hand else {
                panic!("{file} hand {i}: {}", hand.type_name())
            };
            let keys: Vec<&Value> = pairs.iter().map(|(k, _)| k).collect();
            let expected_keys: Vec<Value> = HAND_F32
                .iter()
                .map(|(k, _)| *k)
                .chain(HAND_F64)
                .chain(["extra_info"])
                .map(s)
                .collect();
            assert_eq!(
                keys,
                expected_keys.iter().collect::<Vec<_>>(),
                "{file} hand {i}"
            );

            for (key, shape) in HAND_F32 {
                let a = array(hand.get(key));
                assert_eq!(a.shape, shape, "{file} hand {i} {key}");
                assert_eq!(a.dtype.kind, ScalarKind::F32, "{file} hand {i} {key}");
                let (npz_shape, expected) = npz
                    .read::<f32>(&format!("{file}.{i}.{key}"))
                    .expect("npz entry");
                assert_eq!(npz_shape, shape, "npz {file} hand {i} {key}");
                let got: Vec<u32> = a.to_f64().iter().map(|&v| (v as f32).to_bits()).collect();
                let want: Vec<u32> = expected.iter().map(|v| v.to_bits()).collect();
                assert_eq!(
                    got, want,
                    "{file} hand {i} {key}: bits differ from Python's"
                );
            }
            for key in HAND_F64 {
                let a = array(hand.get(key));
                assert_eq!(a.shape, Vec::<usize>::new(), "{file} hand {i} {key}");
                assert_eq!(a.dtype.kind, ScalarKind::F64, "{file} hand {i} {key}");
                let (_, expected) = npz
                    .read::<f64>(&format!("{file}.{i}.{key}"))
                    .expect("npz entry");
                assert_eq!(a.to_f64(), expected, "{file} hand {i} {key}");
                assert!(expected[0] == 0.0 || expected[0] == 1.0, "{file} {key}");
            }

            let extra = hand.get("extra_info").expect("extra_info");
            let Value::Dict(extra_pairs) = extra else {
                panic!("{file} hand {i}: extra_info is {}", extra.type_name())
            };
            assert_eq!(
                extra_pairs.len(),
                1 + usize::from(detection.is_some()),
                "{file} hand {i}: extra_info keys"
            );
            let fitting = object_array(extra.get("fitting_loss"));
            assert_eq!(fitting.shape, Vec::<usize>::new(), "{file} hand {i}");
            let item = fitting.item().expect("a 0-d array has one item");
            let Value::Dict(loss_pairs) = item else {
                panic!("{file} hand {i}: fitting_loss holds {}", item.type_name())
            };
            assert_eq!(loss_pairs.len(), 1, "{file} hand {i}");
            assert_eq!(
                item.get("reprojection_loss"),
                Some(&Value::Float(loss)),
                "{file} hand {i}"
            );
            let (_, npz_loss) = npz
                .read::<f64>(&format!("{file}.{i}.reprojection_loss"))
                .expect("npz entry");
            assert_eq!(npz_loss[0].to_bits(), loss.to_bits(), "{file} hand {i}");

            let npz_detection = npz
                .read::<i64>(&format!("{file}.{i}.detection_npz_idx"))
                .map(|(_, v)| v[0]);
            assert_eq!(npz_detection, detection, "{file} hand {i}");
            assert_eq!(
                extra.get("detection_npz_idx"),
                detection.map(Value::Int).as_ref(),
                "{file} hand {i}"
            );
        }
    }
}

#[test]
fn object_dtype_codes_and_payload_kinds() {
    let expected = Value::ObjectArray(ObjectArray {
        shape: vec![3],
        items: vec![Value::Int(1), s("two"), Value::None],
    });
    assert_eq!(parse(OBJ_P4), Ok(expected.clone()));
    // 'O', '|O' and the 32-bit 'O4' are the same dtype.
    for code in [&b"X\x01\x00\x00\x00O"[..], b"\x8c\x02|O", b"\x8c\x02O4"] {
        let variant = patch(OBJ_P4, b"\x8c\x02O8", code);
        assert_eq!(parse(&variant), Ok(expected.clone()), "{code:?}");
    }
    // A tuple payload: numpy's __setstate__ refuses it ("object pickle not returning list").
    let tuple = patch(
        &unframed(OBJ_P4),
        b"]\x94(K\x01\x8c\x03two\x94Ne",
        b"(K\x01\x8c\x03two\x94Nt\x94",
    );
    let err = parse(&tuple);
    assert!(
        matches!(
            err,
            Err(PickleError::TypeMismatch {
                expected: "list payload of an object array",
                found: "tuple",
                ..
            })
        ),
        "{err:?}"
    );
}

#[test]
fn object_array_sizes_and_payloads_are_validated() {
    // The list is shorter than the shape says.
    let short = patch(OBJ_P4, b"(K\x01K\x03\x85", b"(K\x01K\x04\x85");
    assert_eq!(
        bad_array_detail(&short),
        "shape [4] of an object array needs 4 elements, payload list has 3"
    );
    // ... or longer.
    let long = patch(OBJ_P4, b"(K\x01K\x03\x85", b"(K\x01K\x01K\x02\x86");
    assert_eq!(
        bad_array_detail(&long),
        "shape [1, 2] of an object array needs 2 elements, payload list has 3"
    );
    // A shape whose product overflows.
    let huge = patch(
        OBJ_P4,
        b"(K\x01K\x03\x85",
        b"(K\x01\x8a\x08\xff\xff\xff\xff\xff\xff\xff\x7fK\x03\x86",
    );
    assert!(bad_array_detail(&huge).contains("overflows"));
    // Raw bytes with the object dtype.
    let bytes = patch(I8_P4, b"\x8c\x02i8", b"\x8c\x02O8");
    assert_eq!(
        bad_array_detail(&bytes),
        "a bytes payload for the object dtype 'O': numpy pickles object arrays as a list of \
         their elements"
    );
    // A list of elements with a numeric dtype.
    let list = patch(OBJ_P4, b"\x8c\x02O8", b"\x8c\x02i8");
    assert_eq!(
        bad_array_detail(&list),
        "a list payload for dtype <i8: only object arrays ('O') are pickled as a list of elements"
    );
    // numpy has no object scalars.
    let scalar = patch(F8_SCALAR, b"\x8c\x02f8", b"\x8c\x02O8");
    assert!(matches!(
        parse(&scalar),
        Err(PickleError::BadCall {
            global: "numpy.core.multiarray.scalar",
            ..
        })
    ));
}

#[test]
fn object_array_elements_are_still_checked_against_the_allow_list() {
    assert_eq!(
        parse(OBJ_EVIL),
        Err(PickleError::DisallowedGlobal {
            offset: 160,
            module: "posix".into(),
            name: "system".into(),
        })
    );
    // The same through GLOBAL (protocol 0/1 style), as `os.system`.
    let os = patch(
        &unframed(OBJ_EVIL),
        b"\x8c\x05posix\x94\x8c\x06system\x94\x93\x94",
        b"cos\nsystem\n\x94",
    );
    assert!(matches!(
        parse(&os),
        Err(PickleError::DisallowedGlobal { module, name, .. }) if module == "os" && name == "system"
    ));
}

/// `levels` nested object arrays of two elements, each holding the previous one twice through
/// the memo (the innermost holds `None` twice): protocol 2 with `GLOBAL`, hand-written.
fn nested_object_arrays(levels: u8) -> Vec<u8> {
    let mut bytes = b"\x80\x02cnumpy._core.multiarray\n_reconstruct\nq\x00cnumpy\nndarray\nq\x01\
        cnumpy\ndtype\n(X\x02\x00\x00\x00O8I00\nI01\ntRq\x02Nq\x03"
        .to_vec();
    for i in 0..levels {
        // _reconstruct(ndarray, (0,), 'b'), then BUILD (1, (2,), dtype('O'), False, [p, p]).
        bytes.extend_from_slice(b"h\x00(h\x01(K\x00tX\x01\x00\x00\x00btR");
        bytes.extend_from_slice(&[
            b'(',
            b'K',
            1,
            b'(',
            b'K',
            2,
            b't',
            b'h',
            2,
            0x89,
            b'(',
            b'h',
            i + 3,
            b'h',
            i + 3,
            b'l',
            b't',
            b'b',
            b'q',
            i + 4,
        ]);
    }
    bytes.push(b'.');
    bytes
}

#[test]
fn self_reference_and_sharing_through_object_arrays_are_bounded() {
    // a[0] = a: numpy prints it, as a tree it never ends.
    assert!(matches!(parse(OBJ_SELF), Err(PickleError::TooDeep { .. })));
    // The hand-written nesting decodes as expected when small...
    let leaf = ObjectArray {
        shape: vec![2],
        items: vec![Value::None, Value::None],
    };
    let two = Value::ObjectArray(ObjectArray {
        shape: vec![2],
        items: vec![Value::ObjectArray(leaf.clone()), Value::ObjectArray(leaf)],
    });
    assert_eq!(parse(&nested_object_arrays(2)), Ok(two));
    // ... and 40 levels ("billion laughs": 2^40 leaves from ~1.6 kB) exceed the budget.
    assert!(matches!(
        parse(&nested_object_arrays(40)),
        Err(PickleError::OverBudget { .. })
    ));
}
