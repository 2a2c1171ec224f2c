//! Animations (specification: "Animations" and "Appendix C: Animation Sampler Interpolation
//! Modes").
//!
//! A channel's sampler is read into a [`Track`]: strictly increasing keyframe times and one value
//! of `width` components per keyframe (three per keyframe for `CUBICSPLINE`: in-tangent, value,
//! out-tangent). Sampling clamps to the first / last keyframe outside the keyframe range and
//! returns a keyframe's value as it is when the time is exactly a keyframe time.

use gltf::json::accessor::{ComponentType, Type};
use gltf::json::animation::{Interpolation, Property};
use gltf::json::validation::Checked;

use crate::accessor::{component_name, type_name, Data};
use crate::{Document, EvalError};

/// The interpolation of a sampler.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Interp {
    Step,
    Linear,
    CubicSpline,
}

/// The animated property of a node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Path {
    Translation,
    Rotation,
    Scale,
    Weights,
}

impl Path {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Path::Translation => "translation",
            Path::Rotation => "rotation",
            Path::Scale => "scale",
            Path::Weights => "weights",
        }
    }
}

/// A sampler's keyframes.
#[derive(Clone, Debug)]
pub(crate) struct Track {
    pub(crate) times: Vec<f64>,
    pub(crate) values: Vec<f64>,
    pub(crate) width: usize,
    pub(crate) interp: Interp,
}

/// One animation channel, resolved: the node and path it drives and its sampler's keyframes.
#[derive(Clone, Debug)]
pub(crate) struct Channel {
    /// The channel's index within its animation.
    pub(crate) index: usize,
    pub(crate) node: usize,
    pub(crate) path: Path,
    pub(crate) track: Track,
}

impl Track {
    /// The value stored for keyframe `k` (for `CUBICSPLINE` the middle of the triplet).
    fn value(&self, k: usize) -> &[f64] {
        let w = self.width;
        let slot = if self.interp == Interp::CubicSpline {
            3 * k + 1
        } else {
            k
        };
        &self.values[slot * w..(slot + 1) * w]
    }

    fn in_tangent(&self, k: usize) -> &[f64] {
        let w = self.width;
        &self.values[3 * k * w..(3 * k + 1) * w]
    }

    fn out_tangent(&self, k: usize) -> &[f64] {
        let w = self.width;
        &self.values[(3 * k + 2) * w..(3 * k + 3) * w]
    }

    /// The track's value at time `t` seconds; `rotation` selects spherical linear interpolation for
    /// `LINEAR` and normalization after `CUBICSPLINE` (`None` when a cubic rotation comes out as
    /// the zero quaternion).
    pub(crate) fn sample(&self, t: f64, rotation: bool) -> Option<Vec<f64>> {
        let n = self.times.len();
        if t <= self.times[0] {
            return Some(self.value(0).to_vec());
        }
        if t >= self.times[n - 1] {
            return Some(self.value(n - 1).to_vec());
        }
        // times[k] <= t < times[k + 1], with 0 <= k < n - 1.
        let k = self.times.partition_point(|&x| x <= t) - 1;
        if self.times[k] == t {
            return Some(self.value(k).to_vec());
        }
        let td = self.times[k + 1] - self.times[k];
        let u = (t - self.times[k]) / td;
        let (vk, vk1) = (self.value(k), self.value(k + 1));
        match self.interp {
            Interp::Step => Some(vk.to_vec()),
            Interp::Linear if rotation => Some(slerp(vk, vk1, u)),
            Interp::Linear => Some(
                vk.iter()
                    .zip(vk1)
                    .map(|(a, b)| (1.0 - u) * a + u * b)
                    .collect(),
            ),
            Interp::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
                let h10 = u3 - 2.0 * u2 + u;
                let h01 = -2.0 * u3 + 3.0 * u2;
                let h11 = u3 - u2;
                let (bk, ak1) = (self.out_tangent(k), self.in_tangent(k + 1));
                let v: Vec<f64> = (0..self.width)
                    .map(|i| h00 * vk[i] + td * h10 * bk[i] + h01 * vk1[i] + td * h11 * ak1[i])
                    .collect();
                if rotation {
                    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if norm == 0.0 || !norm.is_finite() {
                        return None;
                    }
                    Some(v.iter().map(|x| x / norm).collect())
                } else {
                    Some(v)
                }
            }
        }
    }
}

/// Spherical linear interpolation of quaternions `a`, `b` at `u`, as "Spherical Linear
/// Interpolation" in Appendix C gives it. With `d = a · b`, `α = acos(|d|)` and `s = sign(d)`:
///
/// `v = sin(α (1 - u)) / sin(α) · a + s · sin(α u) / sin(α) · b`,
///
/// which follows the shorter arc. When `α` is so small that `sin(α)` cannot be divided by, it is
/// the linear limit `(1 - u) a + s u b`.
pub(crate) fn slerp(a: &[f64], b: &[f64], u: f64) -> Vec<f64> {
    let d: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let s = if d < 0.0 { -1.0 } else { 1.0 };
    let alpha = d.abs().min(1.0).acos();
    let sin_alpha = alpha.sin();
    let (ka, kb) = if sin_alpha < 1e-9 {
        (1.0 - u, s * u)
    } else {
        (
            (alpha * (1.0 - u)).sin() / sin_alpha,
            s * (alpha * u).sin() / sin_alpha,
        )
    };
    a.iter().zip(b).map(|(x, y)| ka * x + kb * y).collect()
}

impl Document {
    fn animation(&self, a: usize) -> Result<&gltf::json::Animation, EvalError> {
        let animations = &self.root.animations;
        animations.get(a).ok_or_else(|| EvalError::IndexOutOfRange {
            kind: "animation",
            index: a,
            count: animations.len(),
            referrer: "the caller".into(),
        })
    }

    /// The keyframe times of sampler `s` of animation `a`: a float32 `SCALAR` accessor, strictly
    /// increasing.
    fn sampler_times(&self, a: usize, s: usize) -> Result<Vec<f64>, EvalError> {
        let anim = self.animation(a)?;
        let sampler = anim
            .samplers
            .get(s)
            .ok_or_else(|| EvalError::IndexOutOfRange {
                kind: "sampler",
                index: s,
                count: anim.samplers.len(),
                referrer: format!("animation {a}"),
            })?;
        let input = sampler.input.value();
        let data = self.read_accessor(input, &format!("animation {a} sampler {s} input"))?;
        let err = |reason: String| EvalError::Sampler {
            animation: a,
            sampler: s,
            reason,
        };
        if data.ty != Type::Scalar || data.component != ComponentType::F32 {
            return Err(err(format!(
                "input accessor {input} is {} {}, not float32 SCALAR",
                component_name(data.component, data.normalized),
                type_name(data.ty)
            )));
        }
        if let Some(k) = data.values.windows(2).position(|w| w[1] <= w[0]) {
            return Err(err(format!(
                "input times are not strictly increasing: keyframe {} is {} after {}",
                k + 1,
                data.values[k + 1],
                data.values[k]
            )));
        }
        Ok(data.values)
    }

    /// The sorted, deduplicated union of the keyframe times of all samplers of animation `a`, in
    /// seconds.
    pub fn keyframe_times(&self, a: usize) -> Result<Vec<f32>, EvalError> {
        let anim = self.animation(a)?;
        let mut times = Vec::new();
        for s in 0..anim.samplers.len() {
            // The values are float32 data widened, so narrowing gives them back exactly.
            times.extend(self.sampler_times(a, s)?.into_iter().map(|t| t as f32));
        }
        times.sort_by(f32::total_cmp);
        times.dedup();
        Ok(times)
    }

    /// Resolves and checks every channel of animation `a`.
    pub(crate) fn channels(&self, a: usize) -> Result<Vec<Channel>, EvalError> {
        let anim = self.animation(a)?;
        let nodes = &self.root.nodes;
        let mut out: Vec<Channel> = Vec::with_capacity(anim.channels.len());
        for (c, channel) in anim.channels.iter().enumerate() {
            let err = |reason: String| EvalError::Channel {
                animation: a,
                channel: c,
                reason,
            };
            let node_index = channel.target.node.value();
            let node = nodes
                .get(node_index)
                .ok_or_else(|| EvalError::IndexOutOfRange {
                    kind: "node",
                    index: node_index,
                    count: nodes.len(),
                    referrer: format!("animation {a} channel {c}"),
                })?;
            let path = match channel.target.path {
                Checked::Valid(Property::Translation) => Path::Translation,
                Checked::Valid(Property::Rotation) => Path::Rotation,
                Checked::Valid(Property::Scale) => Path::Scale,
                Checked::Valid(Property::MorphTargetWeights) => Path::Weights,
                Checked::Invalid => {
                    return Err(err(
                        "target.path is not translation, rotation, scale or weights".into(),
                    ))
                }
            };
            if path != Path::Weights && node.matrix.is_some() {
                return Err(EvalError::ChannelTargetsMatrixNode {
                    animation: a,
                    channel: c,
                    node: node_index,
                    path: path.name(),
                });
            }
            if out.iter().any(|o| o.node == node_index && o.path == path) {
                return Err(err(format!(
                    "node {node_index} {} is targeted by an earlier channel too",
                    path.name()
                )));
            }
            let width = match path {
                Path::Translation | Path::Scale => 3,
                Path::Rotation => 4,
                Path::Weights => {
                    let targets = node
                        .mesh
                        .and_then(|m| self.root.meshes.get(m.value()))
                        .map_or(0, |m| {
                            m.primitives
                                .iter()
                                .map(|p| p.targets.as_ref().map_or(0, Vec::len))
                                .max()
                                .unwrap_or(0)
                        });
                    if targets == 0 {
                        return Err(err(format!(
                            "targets the weights of node {node_index}, which has no morph targets"
                        )));
                    }
                    targets
                }
            };
            let s = channel.sampler.value();
            let sampler = anim
                .samplers
                .get(s)
                .ok_or_else(|| EvalError::IndexOutOfRange {
                    kind: "sampler",
                    index: s,
                    count: anim.samplers.len(),
                    referrer: format!("animation {a} channel {c}"),
                })?;
            let serr = |reason: String| EvalError::Sampler {
                animation: a,
                sampler: s,
                reason,
            };
            let interp = match sampler.interpolation {
                Checked::Valid(Interpolation::Step) => Interp::Step,
                Checked::Valid(Interpolation::Linear) => Interp::Linear,
                Checked::Valid(Interpolation::CubicSpline) => Interp::CubicSpline,
                Checked::Invalid => {
                    return Err(serr(
                        "interpolation is not STEP, LINEAR or CUBICSPLINE".into(),
                    ))
                }
            };
            let times = self.sampler_times(a, s)?;
            if interp == Interp::CubicSpline && times.len() < 2 {
                return Err(serr("CUBICSPLINE needs at least 2 keyframes".into()));
            }
            let output = sampler.output.value();
            let data: Data =
                self.read_accessor(output, &format!("animation {a} sampler {s} output"))?;
            let (ty, floats_only) = match path {
                Path::Translation | Path::Scale => (Type::Vec3, true),
                Path::Rotation => (Type::Vec4, false),
                Path::Weights => (Type::Scalar, false),
            };
            let format_ok = data.ty == ty
                && match (data.component, data.normalized) {
                    (ComponentType::F32, _) => true,
                    (
                        ComponentType::I8
                        | ComponentType::U8
                        | ComponentType::I16
                        | ComponentType::U16,
                        true,
                    ) => !floats_only,
                    _ => false,
                };
            if !format_ok {
                return Err(serr(format!(
                    "output accessor {output} is {} {}, which cannot drive {}",
                    component_name(data.component, data.normalized),
                    type_name(data.ty),
                    path.name()
                )));
            }
            let per_keyframe = if interp == Interp::CubicSpline { 3 } else { 1 };
            let expected = times.len() * per_keyframe * width;
            if data.values.len() != expected {
                return Err(serr(format!(
                    "output accessor {output} has {} values; \
                     {} keyframes of {} x {width} values need {expected}",
                    data.values.len(),
                    times.len(),
                    per_keyframe
                )));
            }
            out.push(Channel {
                index: c,
                node: node_index,
                path,
                track: Track {
                    times,
                    values: data.values,
                    width,
                    interp,
                },
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(times: &[f64], values: &[f64], width: usize, interp: Interp) -> Track {
        Track {
            times: times.to_vec(),
            values: values.to_vec(),
            width,
            interp,
        }
    }

    #[test]
    fn linear_step_and_clamping() {
        let lin = track(&[1.0, 3.0], &[0.0, 10.0], 1, Interp::Linear);
        assert_eq!(lin.sample(2.0, false).unwrap(), vec![5.0]);
        assert_eq!(lin.sample(0.0, false).unwrap(), vec![0.0]);
        assert_eq!(lin.sample(9.0, false).unwrap(), vec![10.0]);
        let step = track(&[0.0, 1.0, 2.0], &[1.0, 2.0, 3.0], 1, Interp::Step);
        assert_eq!(step.sample(0.999, false).unwrap(), vec![1.0]);
        assert_eq!(step.sample(1.0, false).unwrap(), vec![2.0]);
        assert_eq!(step.sample(1.5, false).unwrap(), vec![2.0]);
    }

    #[test]
    fn slerp_takes_the_short_way_and_degenerates_to_lerp() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let a = [0.0, 0.0, 0.0, 1.0];
        let b = [0.0, 0.0, -h, -h]; // the 90-degree rotation about z, as its negative
        let v = slerp(&a, &b, 0.5);
        let (s, c) = (
            std::f64::consts::FRAC_PI_8.sin(),
            std::f64::consts::FRAC_PI_8.cos(),
        );
        let expected = [0.0, 0.0, s, c];
        for k in 0..4 {
            assert!((v[k] - expected[k]).abs() < 1e-15, "{v:?}");
        }
        let same = slerp(&a, &a, 0.3);
        assert_eq!(same, a.to_vec());
    }
}
