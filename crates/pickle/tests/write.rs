//! `pickle::to_bytes` round trips through `pickle::parse`: numbers, strings, containers,
//! numpy arrays (f32, f64, 0-d) and object arrays come back equal.

use pickle::{parse, to_bytes, NdArray, ObjectArray, Value};

fn s(x: &str) -> Value {
    Value::Str(x.into())
}

#[test]
fn values_round_trip() {
    let long = "x".repeat(300);
    let value = Value::List(vec![Value::Dict(vec![
        (s("keypoints_2d"), Value::Array(NdArray::from_f32(&[21, 3], &(0..63).map(|i| i as f32 * 0.5).collect::<Vec<_>>()))),
        (s("right"), Value::Array(NdArray::from_f64(&[], &[1.0]))),
        (s("extra_info"), Value::Dict(vec![(s("fitting_loss"), Value::ObjectArray(ObjectArray { shape: vec![], items: vec![Value::Dict(vec![(s("reprojection_loss"), Value::Float(796.25))])] }))])),
        (s("n"), Value::Int(-70000)),
        (s("big"), Value::Int(1 << 40)),
        (s("t"), Value::Tuple(vec![Value::Bool(true), Value::None, Value::Bytes(vec![0, 255, 7])])),
        (s(&long), Value::List(vec![])),
    ])]);
    let bytes = to_bytes(&value).unwrap();
    assert_eq!(parse(&bytes).unwrap(), value);
    assert_eq!(&bytes[..2], &[0x80, 4]);
}

