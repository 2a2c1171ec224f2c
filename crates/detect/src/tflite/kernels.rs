//! TFLite's arithmetic that torch does not share: SAME padding (asymmetric, the extra
//! row/column after), and RESIZE_BILINEAR's source coordinates in its three modes.

use tch::{Device, Kind, Tensor};

use super::model::{Activation, Padding};

/// Output size and (before, after) padding of one spatial dimension, as TFLite computes
/// them (see tensorflow/lite/kernels/padding.h): with `eff = (filter - 1) * dilation + 1`,
/// SAME gives `out = ceil(input / stride)` and pads
/// `total = max((out - 1) * stride + eff - input, 0)`, `before = total / 2`,
/// `after = total - before`; VALID gives `out = (input - eff + stride) / stride` and no
/// padding. `None` when the output would be empty or an argument is not positive.
///
/// ```
/// use detect::tflite::{conv_padding, Padding};
/// // 5 wide, 3 wide filter, stride 2: 3 outputs, one pad cell each side.
/// assert_eq!(conv_padding(Padding::Same, 5, 3, 2, 1), Some((3, 1, 1)));
/// // 4 wide, stride 2: 2 outputs, the only pad cell goes after.
/// assert_eq!(conv_padding(Padding::Same, 4, 3, 2, 1), Some((2, 0, 1)));
/// assert_eq!(conv_padding(Padding::Valid, 4, 3, 2, 1), Some((1, 0, 0)));
/// ```
pub fn conv_padding(padding: Padding, input: i64, filter: i64, stride: i64, dilation: i64) -> Option<(i64, i64, i64)> {
    if input < 1 || filter < 1 || stride < 1 || dilation < 1 {
        return None;
    }
    let eff = (filter - 1).checked_mul(dilation)? + 1;
    let out = match padding {
        Padding::Same => (input + stride - 1) / stride,
        Padding::Valid => (input - eff + stride) / stride,
    };
    if out < 1 {
        return None;
    }
    match padding {
        Padding::Same => {
            let total = ((out - 1) * stride + eff - input).max(0);
            let before = total / 2;
            Some((out, before, total - before))
        }
        Padding::Valid => Some((out, 0, 0)),
    }
}

/// One output coordinate of RESIZE_BILINEAR: the two source indices and the weight of the
/// second (see tensorflow/lite/kernels/internal/reference/resize_bilinear.h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Tap {
    pub lower: i64,
    pub upper: i64,
    /// `source - lower`, applied as `(1 - w) * in[lower] + w * in[upper]`.
    pub weight: f32,
}

/// TFLite's source coordinates for resizing `input` cells to `output`, in f32 as its kernel
/// computes them. `scale = input / output`, or `(input - 1) / (output - 1)` with
/// `align_corners` (and `output > 1`); the source is `(dst + 0.5) * scale - 0.5` with
/// `half_pixel_centers`, else `dst * scale` (TF's legacy mode when neither flag is set).
/// The lower index is clamped at 0 and the upper at `input - 1`.
pub(crate) fn resize_taps(input: i64, output: i64, align_corners: bool, half_pixel_centers: bool) -> Vec<Tap> {
    let mut scale = input as f32 / output as f32;
    if align_corners && output > 1 {
        scale = (input - 1) as f32 / (output - 1) as f32;
    }
    (0..output)
        .map(|dst| {
            let src = if half_pixel_centers { (dst as f32 + 0.5) * scale - 0.5 } else { dst as f32 * scale };
            let lower = (src.floor() as i64).max(0);
            let upper = (src.ceil() as i64).min(input - 1);
            Tap { lower, upper, weight: src - lower as f32 }
        })
        .collect()
}

/// Bilinear resize of an NCHW tensor to `size` (height, width) with TFLite's coordinates
/// ([`resize_taps`]). Two of TFLite's modes are torch's own `upsample_bilinear2d`, which
/// computes the same source coordinates (in f32, the lower index clamped at 0 and the upper
/// at the last cell): `half_pixel_centers` is torch's `align_corners = false` and
/// `align_corners` is torch's `align_corners = true`. The others (TF's legacy mode and both
/// flags together) are resized here, one dimension after the other.
pub(crate) fn resize_bilinear_nchw(
    x: &Tensor,
    size: [i64; 2],
    align_corners: bool,
    half_pixel_centers: bool,
) -> Result<Tensor, tch::TchError> {
    if align_corners != half_pixel_centers {
        return x.f_upsample_bilinear2d(size, align_corners, None, None);
    }
    let (_, _, h, w) = x.size4()?;
    let along = |x: &Tensor, dim: i64, input: i64, output: i64| -> Result<Tensor, tch::TchError> {
        let taps = resize_taps(input, output, align_corners, half_pixel_centers);
        let device = x.device();
        let index = |f: fn(&Tap) -> i64| Tensor::f_from_slice(&taps.iter().map(f).collect::<Vec<i64>>())?.f_to_device(device);
        let lower = x.f_index_select(dim, &index(|t| t.lower)?)?;
        let upper = x.f_index_select(dim, &index(|t| t.upper)?)?;
        // Weights broadcast along `dim`: [out, 1] for height (dim 2), [out] for width (dim 3).
        let weights: Vec<f32> = taps.iter().map(|t| t.weight).collect();
        let mut wt = Tensor::f_from_slice(&weights)?.f_to_device(device)?;
        if dim == 2 {
            wt = wt.f_unsqueeze(1)?;
        }
        let one_minus = wt.f_neg()?.f_add_scalar(1.0)?;
        lower.f_mul(&one_minus)?.f_add(&upper.f_mul(&wt)?)
    };
    let y = along(x, 2, h, size[0])?;
    along(&y, 3, w, size[1])
}

/// An NHWC tensor padded spatially with `value`: `top` / `bottom` rows and `left` / `right`
/// columns. The interior is copied once and only the border is filled (torch's generic
/// constant padding fills the whole output first, about twice the memory traffic).
pub(crate) fn pad_nhwc(x: &Tensor, [top, bottom, left, right]: [i64; 4], value: f64) -> Result<Tensor, tch::TchError> {
    let (n, h, w, c) = x.size4()?;
    let out = Tensor::f_empty([n, h + top + bottom, w + left + right, c], (x.kind(), x.device()))?;
    out.f_narrow(1, top, h)?.f_narrow(2, left, w)?.f_copy_(x)?;
    let border = |dim: i64, start: i64, len: i64, rows: Option<(i64, i64)>| -> Result<(), tch::TchError> {
        if len > 0 {
            let mut part = out.f_narrow(dim, start, len)?;
            if let Some((from, count)) = rows {
                part = part.f_narrow(1, from, count)?;
            }
            let _ = part.f_fill_(value)?;
        }
        Ok(())
    };
    border(1, 0, top, None)?;
    border(1, top + h, bottom, None)?;
    border(2, 0, left, Some((top, h)))?;
    border(2, left + w, right, Some((top, h)))?;
    Ok(out)
}

/// Applies a fused activation in place: `x` must be a fresh result that nothing else
/// shares (every caller passes an operator's own output).
pub(crate) fn activate(mut x: Tensor, activation: Activation) -> Result<Tensor, tch::TchError> {
    match activation {
        Activation::None => {}
        Activation::Relu => {
            let _ = x.f_relu_()?;
        }
        Activation::ReluN1To1 => {
            let _ = x.f_clamp_(-1.0, 1.0)?;
        }
        Activation::Relu6 => {
            let _ = x.f_clamp_(0.0, 6.0)?;
        }
        Activation::Tanh => {
            let _ = x.f_tanh_()?;
        }
    }
    Ok(x)
}

/// A float32 tensor from little-endian bytes (`Float32`) or half floats (`Float16`,
/// widened), on the CPU.
pub(crate) fn float_tensor(bytes: &[u8], shape: &[i64], half: bool) -> Result<Tensor, tch::TchError> {
    let kind = if half { Kind::Half } else { Kind::Float };
    Tensor::f_from_data_size(bytes, shape, kind)?.f_to_kind(Kind::Float)?.f_to_device(Device::Cpu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_padding_matches_tflite_formula() {
        // (input, filter, stride, dilation) -> (out, before, after), computed by hand from
        // total = max((out - 1) * stride + (filter - 1) * dilation + 1 - input, 0).
        let cases = [
            ((192, 5, 1, 1), (192, 2, 2)),
            ((192, 3, 2, 1), (96, 0, 1)), // total 1: the extra cell goes after
            ((193, 3, 2, 1), (97, 1, 1)),
            ((224, 3, 2, 1), (112, 0, 1)),
            ((7, 2, 2, 1), (4, 0, 1)),
            ((6, 1, 2, 1), (3, 0, 0)), // total would be -1: clamped to 0
            ((10, 3, 1, 2), (10, 2, 2)), // effective filter 5
            ((10, 3, 3, 2), (4, 2, 2)), // total (4-1)*3 + 5 - 10 = 4
            ((1, 3, 2, 1), (1, 1, 1)),
        ];
        for ((i, k, s, d), expected) in cases {
            assert_eq!(conv_padding(Padding::Same, i, k, s, d), Some(expected), "SAME in {i} k {k} s {s} d {d}");
        }
        assert_eq!(conv_padding(Padding::Valid, 192, 3, 2, 1), Some((95, 0, 0)));
        assert_eq!(conv_padding(Padding::Valid, 10, 3, 1, 2), Some((6, 0, 0)));
        assert_eq!(conv_padding(Padding::Valid, 2, 3, 1, 1), None);
        assert_eq!(conv_padding(Padding::Same, 0, 3, 1, 1), None);
        assert_eq!(conv_padding(Padding::Same, 5, 3, 0, 1), None);
    }

    fn values(x: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(x.flatten(0, -1)).unwrap()
    }

    fn assert_close(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}: length");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 1e-6 * w.abs().max(1.0) * 4.0, "{what}: element {i} is {g}, expected {w} (all: {got:?})");
        }
    }

    /// A 1 x 1 x 1 x 2 row [10, 20] resized to width 4 and a 1 x 1 x 2 x 1 column [1, 3]
    /// resized to height 3, in every flag combination, against values worked by hand.
    #[test]
    fn resize_bilinear_modes_match_hand_values() {
        let row = Tensor::from_slice(&[10f32, 20.]).reshape([1, 1, 1, 2]);
        let col = Tensor::from_slice(&[1f32, 3.]).reshape([1, 1, 2, 1]);
        let cases: [(bool, bool, [f32; 4], [f32; 3]); 4] = [
            // Legacy (neither flag): src = dst * 2/4 = 0, .5, 1, 1.5 (upper clamped to 1);
            // column: src = dst * 2/3 = 0, .667, 1.333.
            (false, false, [10., 15., 20., 20.], [1., 1. + 2. * (2. / 3.), 3.]),
            // align_corners: scale (2-1)/(4-1) = 1/3: src = 0, 1/3, 2/3, 1; column scale 1/2.
            (true, false, [10., 10. + 10. / 3., 10. + 20. / 3., 20.], [1., 2., 3.]),
            // half_pixel_centers: src = (dst + .5) * .5 - .5 = -.25, .25, .75, 1.25, the
            // lower index clamped to 0 and the upper to 1; column src = -1/6, .5, 7/6.
            (false, true, [10., 12.5, 17.5, 20.], [1., 2., 3.]),
            // Both (TFLite's reader refuses this; the formula still composes): scale 1/3,
            // src = (dst + .5) / 3 - .5 = -1/3, 0, 1/3, 2/3; column scale 1/2: -.25, .25, .75.
            (true, true, [10., 10., 10. + 10. / 3., 10. + 20. / 3.], [1., 1.5, 2.5]),
        ];
        for (align, half, want_row, want_col) in cases {
            let what = format!("align_corners {align}, half_pixel_centers {half}");
            let r = resize_bilinear_nchw(&row, [1, 4], align, half).unwrap();
            assert_eq!(r.size(), [1, 1, 1, 4]);
            assert_close(&values(&r), &want_row, &format!("row, {what}"));
            let c = resize_bilinear_nchw(&col, [3, 1], align, half).unwrap();
            assert_eq!(c.size(), [1, 1, 3, 1]);
            assert_close(&values(&c), &want_col, &format!("column, {what}"));
        }
    }

    /// The border-only fill gives torch's constant padding, for every side alone and together.
    #[test]
    fn pad_nhwc_matches_constant_padding() {
        let x = Tensor::from_slice(&(0..2 * 3 * 4 * 5).map(|v| v as f32 - 50.0).collect::<Vec<_>>()).reshape([2, 3, 4, 5]);
        for pads in [[0, 1, 0, 1], [1, 2, 1, 2], [2, 0, 0, 0], [0, 0, 0, 3], [0, 0, 0, 0]] {
            let [t, b, l, r] = pads;
            for value in [0.0, f64::NEG_INFINITY] {
                let want = x.constant_pad_nd([0, 0, l, r, t, b]);
                let want = if value == 0.0 { want } else { x.pad([0, 0, l, r, t, b], "constant", value) };
                let got = pad_nhwc(&x, pads, value).unwrap();
                assert_eq!(got.size(), want.size(), "{pads:?}");
                assert!(got.eq_tensor(&want).all().int64_value(&[]) == 1, "{pads:?} {value}");
            }
        }
    }

    /// Both dimensions at once: a 2 x 2 image doubled with half-pixel centres gives the
    /// separable products of the 1-D weights (.75/.25 inside, edges clamped).
    #[test]
    fn resize_bilinear_two_dimensions() {
        // [[0, 4], [8, 12]] -> 4 x 4. Row taps: -.25 -> 0, .25, .75, 1.25 -> 1.
        let x = Tensor::from_slice(&[0f32, 4., 8., 12.]).reshape([1, 1, 2, 2]);
        let y = resize_bilinear_nchw(&x, [4, 4], false, true).unwrap();
        let line = |a: f32, b: f32| [a, 0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b, b];
        let top = line(0., 4.);
        let bottom = line(8., 12.);
        let mut want = Vec::new();
        for wy in [0f32, 0.25, 0.75, 1.] {
            for k in 0..4 {
                want.push((1. - wy) * top[k] + wy * bottom[k]);
            }
        }
        assert_close(&values(&y), &want, "2-D half-pixel");
    }
}
