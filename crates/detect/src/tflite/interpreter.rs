//! [`Interpreter`]: runs a [`Model`]'s graph on libtorch with TFLite's float semantics.
//!
//! The graph speaks NHWC; torch's operators take NCHW shapes. Inside the executor every 4-D
//! activation that comes out of a convolution, pooling or resize has an NCHW shape and NHWC
//! memory (torch's channels-last format): on the CPU torch's depthwise convolution, max
//! pooling and bilinear resize are several times faster on it than on contiguous NCHW
//! (a 5x5 depthwise convolution of 32 x 96 x 96: about 10x), 1x1 convolutions become one
//! matrix product of the pixel rows, and the NHWC view is free. The layout-sensitive
//! operators are mapped: CONCATENATION's axis, MEAN's axes, PAD's paddings and the
//! broadcasting of ADD / PRELU are translated to NCHW, while RESHAPE and FULLY_CONNECTED,
//! which depend on the NHWC element order, read the NHWC view. Graph outputs are returned
//! in NHWC, contiguous.
//!
//! Construction does the one-off work: DEQUANTIZE of constant float16 weights is folded
//! into float32 constants, filters are converted to torch's layout (OHWI to OIHW,
//! depthwise `[1, kh, kw, C*M]` to `[C*M, 1, kh, kw]` with C groups) and moved to the
//! device, index tensors (shapes, axes, paddings, sizes) are read, and every operator's
//! inputs are checked to exist before it runs. Each run checks every result against the
//! shape the model declares, so a layout or batch mistake is an error, not wrong numbers.

use tch::{Device, Kind, Tensor};

use super::kernels::{activate, conv_padding, float_tensor, pad_nhwc, resize_bilinear_nchw};
use super::model::{Activation, ConvOptions, DType, Model, OpKind, PoolOptions, TensorInfo};
use super::TfliteError;

/// A model prepared to run on one device. Runs take `&self` and keep no state between
/// calls; the interpreter can move to another thread (`Send`; tch tensors are not `Sync`).
pub struct Interpreter {
    device: Device,
    tensors: Vec<TensorInfo>,
    /// Float32 constants on the device, in the model's (NHWC) layout, by tensor index.
    constants: Vec<Option<Tensor>>,
    inputs: Vec<usize>,
    outputs: Vec<usize>,
    steps: Vec<Step>,
}

impl std::fmt::Debug for Interpreter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Interpreter")
            .field("device", &self.device)
            .field("inputs", &self.inputs.iter().map(|&i| &self.tensors[i]).collect::<Vec<_>>())
            .field("outputs", &self.outputs.iter().map(|&i| &self.tensors[i]).collect::<Vec<_>>())
            .field("steps", &self.steps.len())
            .finish()
    }
}

/// The time one operator took in [`Interpreter::profile`].
#[derive(Debug, Clone, PartialEq)]
pub struct StepTime {
    /// The operator's index in the graph.
    pub index: usize,
    /// Its TFLite name (`CONV_2D`, ...).
    pub operator: &'static str,
    /// Its output's shape as the executor holds it (NCHW inside the graph, see the module docs).
    pub output_shape: Vec<i64>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// One operator ready to run.
struct Step {
    /// The operator's index in the graph (for messages).
    index: usize,
    name: &'static str,
    kernel: Kernel,
    /// Tensors the kernel reads at run time, in the operator's input order.
    inputs: Vec<usize>,
    output: usize,
    /// Activations read for the last time by this step, dropped after it.
    release: Vec<usize>,
}

enum Kernel {
    /// CONV_2D and DEPTHWISE_CONV_2D (`groups` > 1), weights OIHW.
    Conv { weight: Tensor, bias: Option<Tensor>, filter: [i64; 2], groups: i64, options: ConvOptions },
    /// A 1x1 CONV_2D with stride 1: a matrix product of the NHWC rows with `weight`
    /// (`[in, out]`), plus the bias.
    Pointwise { weight: Tensor, bias: Option<Tensor>, activation: Activation },
    MaxPool(PoolOptions),
    /// `in_place`: the operand (0 or 1) whose storage takes the sum, when that operand is
    /// a fresh result of an earlier operator, read for the last time here, of the output's
    /// shape (set after the graph is prepared).
    Add { activation: Activation, in_place: Option<usize> },
    /// `channel_alpha`: a constant alpha that varies only along channels, as `[C]` for
    /// torch's per-channel kernel; other alphas broadcast like ADD's operands.
    Prelu { channel_alpha: Option<Tensor> },
    /// (before, after) per NHWC dimension.
    Pad(Vec<[i64; 2]>),
    ResizeBilinear { size: [i64; 2], align_corners: bool, half_pixel_centers: bool },
    Reshape(Vec<i64>),
    /// Non-negative NHWC axis.
    Concatenation { axis: i64, activation: Activation },
    /// Non-negative NHWC axes.
    Mean { axes: Vec<i64>, keep_dims: bool },
    FullyConnected { weight: Tensor, bias: Option<Tensor>, keep_num_dims: bool, activation: Activation },
    Logistic,
    /// DEQUANTIZE of an activation (float16 to float32); constant inputs are folded.
    Dequantize,
}

/// An activation at run time: when `nchw` (4-D only), a tensor of NCHW shape whose memory
/// is NHWC (torch's channels-last format, see [`channels_last`]); else in the graph's layout.
struct Value {
    t: Tensor,
    nchw: bool,
}

/// `t` (4-D, NCHW shape) with channels-last memory: itself when it already is, else a copy.
fn channels_last(t: Tensor) -> Result<Tensor, tch::TchError> {
    let nhwc = t.f_permute([0, 2, 3, 1])?;
    if nhwc.is_contiguous() {
        Ok(t)
    } else {
        nhwc.f_contiguous()?.f_permute([0, 3, 1, 2])
    }
}

/// A channels-last NCHW tensor padded spatially through its NHWC view ([`pad_nhwc`]), so
/// the result is channels-last too.
fn pad_channels_last(x: &Tensor, pads: [i64; 4], value: f64) -> Result<Tensor, tch::TchError> {
    pad_nhwc(&x.f_permute([0, 2, 3, 1])?, pads, value)?.f_permute([0, 3, 1, 2])
}

impl Value {
    fn natural(t: Tensor) -> Self {
        Value { t, nchw: false }
    }
    /// An NCHW-shaped result, stored channels-last.
    fn nchw(t: Tensor) -> Result<Self, tch::TchError> {
        Ok(Value { t: channels_last(t)?, nchw: true })
    }
    /// A result in the layout `nchw` says.
    fn of(t: Tensor, nchw: bool) -> Result<Self, tch::TchError> {
        if nchw {
            Self::nchw(t)
        } else {
            Ok(Self::natural(t))
        }
    }
    /// The tensor in the graph's layout (a view: contiguous when `nchw`).
    fn to_nhwc(&self) -> Result<Tensor, tch::TchError> {
        if self.nchw {
            self.t.f_permute([0, 2, 3, 1])
        } else {
            Ok(self.t.shallow_clone())
        }
    }
    /// The tensor as NCHW with channels-last memory (torch's fast CPU kernels for depthwise
    /// convolution, pooling and resizing want it); `None` when it is not 4-D.
    fn to_nchw(&self) -> Option<Result<Tensor, tch::TchError>> {
        if self.nchw {
            Some(Ok(self.t.shallow_clone()))
        } else if self.t.dim() == 4 {
            // An NHWC tensor is channels-last NCHW once permuted (copied first if strided).
            Some(self.t.f_contiguous().and_then(|t| t.f_permute([0, 3, 1, 2])))
        } else {
            None
        }
    }
    /// The shape in the graph's layout.
    fn nhwc_shape(&self) -> Vec<i64> {
        let s = self.t.size();
        if self.nchw {
            vec![s[0], s[2], s[3], s[1]]
        } else {
            s
        }
    }
    /// The tensor made ready for NumPy-style broadcasting against NCHW operands: 4-D in
    /// NCHW order, lower ranks padded with leading ones (as broadcasting does) first.
    fn broadcast_nchw(&self) -> Result<Option<Tensor>, tch::TchError> {
        if self.nchw {
            return Ok(Some(self.t.shallow_clone()));
        }
        let s = self.t.size();
        if s.len() > 4 {
            return Ok(None);
        }
        let mut shape = vec![1; 4 - s.len()];
        shape.extend_from_slice(&s);
        Ok(Some(self.t.f_reshape(&shape)?.f_permute([0, 3, 1, 2])?))
    }
}

/// NHWC axis `a` of a 4-D tensor as an NCHW axis.
fn nchw_axis(a: i64) -> i64 {
    [0, 2, 3, 1][a as usize]
}

/// Integers of a constant index tensor (INT32 or INT64).
fn const_ints(model: &Model, id: usize, name: &'static str, index: usize, what: &str) -> Result<Vec<i64>, TfliteError> {
    let info = &model.tensors()[id];
    let Some(bytes) = model.constant(id) else {
        return Err(TfliteError::op(name, index, format!("its {what} `{}` must be a constant; computed ones are not supported", info.name)));
    };
    match info.dtype {
        DType::Int32 => Ok(bytes.chunks_exact(4).map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]]))).collect()),
        DType::Int64 => Ok(bytes.chunks_exact(8).map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect()),
        d => Err(TfliteError::op(name, index, format!("its {what} `{}` is {d}, expected INT32 or INT64", info.name))),
    }
}

impl Interpreter {
    /// Prepares `model` to run on `device` (see the module docs for what is done here).
    ///
    /// # Errors
    /// An operator, option or tensor type the executor does not implement
    /// ([`TfliteError::UnsupportedOperator`], [`TfliteError::Operator`]), a weight that is
    /// not a constant of the expected shape, or libtorch failing to build or move a
    /// constant ([`TfliteError::Torch`], [`TfliteError::Tensor`]).
    pub fn new(model: &Model, device: Device) -> Result<Interpreter, TfliteError> {
        tch::no_grad(|| Self::build(model, device))
    }

    fn build(model: &Model, device: Device) -> Result<Interpreter, TfliteError> {
        let tensors = model.tensors().to_vec();
        let n = tensors.len();
        let (input_ids, output_ids) = model.io_ids();

        // Float32 constants, on the CPU while the graph is prepared.
        let mut constants: Vec<Option<Tensor>> = (0..n).map(|_| None).collect();
        let mut available: Vec<bool> = (0..n).map(|i| model.constant(i).is_some()).collect();
        for &i in input_ids {
            available[i] = true;
        }
        let torch_err = |name: &'static str, index: usize| move |e| TfliteError::torch(name, index, e);
        for (i, info) in tensors.iter().enumerate() {
            if let (Some(bytes), DType::Float32) = (model.constant(i), info.dtype) {
                constants[i] = Some(float_tensor(bytes, &info.shape, false).map_err(|e| TfliteError::tensor(&info.name, e))?);
            }
        }

        let mut steps = Vec::new();
        for (index, op) in model.operators().iter().enumerate() {
            let name = op.kind.name();
            if let OpKind::Other { code } = op.kind {
                return Err(TfliteError::UnsupportedOperator { code, name, index });
            }
            let err = |message: String| TfliteError::op(name, index, message);
            let [output] = op.outputs[..] else {
                return Err(err(format!("it has {} outputs, expected 1", op.outputs.len())));
            };
            // Inputs by position; a missing optional one (-1) is `None`.
            let input = |k: usize| op.inputs.get(k).copied().flatten();
            let need = |k: usize, what: &str| input(k).ok_or_else(|| err(format!("its {what} (input {k}) is missing")));
            for &i in op.inputs.iter().flatten() {
                if !available[i] {
                    return Err(err(format!("its input `{}` is neither a graph input, a constant nor an earlier operator's output", tensors[i].name)));
                }
            }
            let float_const = |k: usize, what: &str| -> Result<Tensor, TfliteError> {
                let id = need(k, what)?;
                constants[id].as_ref().map(Tensor::shallow_clone).ok_or_else(|| {
                    err(format!("its {what} `{}` ({}) must be a float32 constant", tensors[id].name, tensors[id].dtype))
                })
            };
            let bias = |k: usize, channels: i64| -> Result<Option<Tensor>, TfliteError> {
                match input(k) {
                    None => Ok(None),
                    Some(_) => {
                        let b = float_const(k, "bias")?;
                        if b.size() != [channels] {
                            return Err(err(format!("its bias has shape {:?}, expected [{channels}]", b.size())));
                        }
                        Ok(Some(b.f_to_device(device).map_err(torch_err(name, index))?))
                    }
                }
            };
            let activation_input = |k: usize| -> Result<usize, TfliteError> {
                let id = need(k, "input")?;
                match tensors[id].dtype {
                    DType::Float32 => Ok(id),
                    d => Err(err(format!("its input `{}` is {d}; only FLOAT32 activations are supported", tensors[id].name))),
                }
            };
            let rank4_input = |k: usize| -> Result<(usize, i64), TfliteError> {
                let id = activation_input(k)?;
                match tensors[id].shape[..] {
                    [_, _, _, c] => Ok((id, c)),
                    ref s => Err(err(format!("its input `{}` has shape {s:?}, expected 4-D NHWC", tensors[id].name))),
                }
            };

            let (kernel, inputs) = match &op.kind {
                OpKind::Dequantize => {
                    let id = need(0, "input")?;
                    match (model.constant(id), tensors[id].dtype) {
                        (Some(bytes), DType::Float16) => {
                            let t = float_tensor(bytes, &tensors[id].shape, true).map_err(torch_err(name, index))?;
                            constants[output] = Some(t);
                            available[output] = true;
                            continue;
                        }
                        (None, DType::Float16) => (Kernel::Dequantize, vec![id]),
                        (_, d) => return Err(err(format!("dequantizing {d} is not supported (only FLOAT16)"))),
                    }
                }
                OpKind::Conv2d(options) => {
                    let (x, in_c) = rank4_input(0)?;
                    let w = float_const(1, "filter")?;
                    let [out_c, kh, kw, w_in] = w.size()[..] else {
                        return Err(err(format!("its filter has shape {:?}, expected [out, h, w, in]", w.size())));
                    };
                    if w_in < 1 || in_c % w_in != 0 {
                        return Err(err(format!("its input has {in_c} channels, which the filter's {w_in} do not divide")));
                    }
                    let groups = in_c / w_in;
                    if out_c % groups != 0 {
                        return Err(err(format!("{out_c} output channels cannot form {groups} groups")));
                    }
                    let pointwise = kh == 1 && kw == 1 && groups == 1 && options.stride == [1, 1];
                    let kernel = if pointwise {
                        let weight = w.f_reshape([out_c, w_in]).and_then(|t| t.f_tr()).and_then(|t| t.f_contiguous()).and_then(|t| t.f_to_device(device)).map_err(torch_err(name, index))?;
                        Kernel::Pointwise { weight, bias: bias(2, out_c)?, activation: options.activation }
                    } else {
                        let weight = w.f_permute([0, 3, 1, 2]).and_then(|t| t.f_contiguous()).and_then(|t| t.f_to_device(device)).map_err(torch_err(name, index))?;
                        Kernel::Conv { weight, bias: bias(2, out_c)?, filter: [kh, kw], groups, options: *options }
                    };
                    (kernel, vec![x])
                }
                OpKind::DepthwiseConv2d { options, depth_multiplier } => {
                    let (x, in_c) = rank4_input(0)?;
                    let w = float_const(1, "filter")?;
                    let [1, kh, kw, out_c] = w.size()[..] else {
                        return Err(err(format!("its filter has shape {:?}, expected [1, h, w, channels]", w.size())));
                    };
                    if in_c < 1 || out_c % in_c != 0 {
                        return Err(err(format!("its filter's {out_c} channels are not a multiple of the input's {in_c}")));
                    }
                    let multiplier = out_c / in_c;
                    if *depth_multiplier != 0 && i64::from(*depth_multiplier) != multiplier {
                        return Err(err(format!("depth_multiplier {depth_multiplier} does not match {out_c} filter channels over {in_c} input channels")));
                    }
                    // Output channel ic * M + m is torch's group ic, member m.
                    let weight = w.f_permute([3, 0, 1, 2]).and_then(|t| t.f_contiguous()).and_then(|t| t.f_to_device(device)).map_err(torch_err(name, index))?;
                    let kernel = Kernel::Conv { weight, bias: bias(2, out_c)?, filter: [kh, kw], groups: in_c, options: *options };
                    (kernel, vec![x])
                }
                OpKind::MaxPool2d(options) => (Kernel::MaxPool(*options), vec![rank4_input(0)?.0]),
                OpKind::Add { activation } => (Kernel::Add { activation: *activation, in_place: None }, vec![activation_input(0)?, activation_input(1)?]),
                OpKind::Prelu => {
                    let (x, alpha) = (activation_input(0)?, activation_input(1)?);
                    let a_shape = &tensors[alpha].shape;
                    let per_channel = tensors[x].shape.len() == 4
                        && a_shape.len() <= 4
                        && a_shape.last() == tensors[x].shape.last()
                        && a_shape.iter().rev().skip(1).all(|&d| d == 1);
                    let channel_alpha = match (&constants[alpha], per_channel) {
                        (Some(a), true) => Some(a.f_flatten(0, -1).and_then(|t| t.f_contiguous()).and_then(|t| t.f_to_device(device)).map_err(torch_err(name, index))?),
                        _ => None,
                    };
                    (Kernel::Prelu { channel_alpha }, vec![x, alpha])
                }
                OpKind::Logistic => (Kernel::Logistic, vec![activation_input(0)?]),
                OpKind::Pad => {
                    let x = activation_input(0)?;
                    let rank = tensors[x].shape.len();
                    let p = const_ints(model, need(1, "paddings")?, name, index, "paddings")?;
                    if p.len() != 2 * rank {
                        return Err(err(format!("{} padding values for a {rank}-D input, expected {}", p.len(), 2 * rank)));
                    }
                    if let Some(v) = p.iter().find(|&&v| v < 0) {
                        return Err(err(format!("negative padding {v} is not supported")));
                    }
                    (Kernel::Pad(p.chunks_exact(2).map(|c| [c[0], c[1]]).collect()), vec![x])
                }
                OpKind::ResizeBilinear { align_corners, half_pixel_centers } => {
                    let (x, _) = rank4_input(0)?;
                    let size = const_ints(model, need(1, "size")?, name, index, "size")?;
                    let [h, w] = size[..] else {
                        return Err(err(format!("its size has {} values, expected 2", size.len())));
                    };
                    if h < 1 || w < 1 {
                        return Err(err(format!("output size {h} x {w} must be positive")));
                    }
                    (Kernel::ResizeBilinear { size: [h, w], align_corners: *align_corners, half_pixel_centers: *half_pixel_centers }, vec![x])
                }
                OpKind::Reshape { new_shape } => {
                    let x = activation_input(0)?;
                    // TFLite takes the shape input when it is a 1-D int32 tensor, else the
                    // options (see tensorflow/lite/kernels/reshape.cc).
                    let shape_input = input(1).filter(|&id| tensors[id].shape.len() == 1 && tensors[id].dtype == DType::Int32);
                    let shape = match (shape_input, new_shape) {
                        (Some(id), _) => const_ints(model, id, name, index, "shape")?,
                        (None, Some(s)) => s.iter().map(|&d| i64::from(d)).collect(),
                        (None, None) => return Err(err("it has neither a shape input nor new_shape options".into())),
                    };
                    if shape.iter().filter(|&&d| d == -1).count() > 1 || shape.iter().any(|&d| d < -1) {
                        return Err(err(format!("invalid new shape {shape:?}")));
                    }
                    (Kernel::Reshape(shape), vec![x])
                }
                OpKind::Concatenation { axis, activation } => {
                    let ids = (0..op.inputs.len()).map(activation_input).collect::<Result<Vec<_>, _>>()?;
                    let rank = tensors[output].shape.len() as i64;
                    let a = i64::from(*axis);
                    let a = if a < 0 { a + rank } else { a };
                    if !(0..rank).contains(&a) {
                        return Err(err(format!("axis {axis} is out of range for {rank}-D tensors")));
                    }
                    (Kernel::Concatenation { axis: a, activation: *activation }, ids)
                }
                OpKind::Mean { keep_dims } => {
                    let x = activation_input(0)?;
                    let rank = tensors[x].shape.len() as i64;
                    let mut axes = Vec::new();
                    for a in const_ints(model, need(1, "axes")?, name, index, "axes")? {
                        let a = if a < 0 { a + rank } else { a };
                        if !(0..rank).contains(&a) {
                            return Err(err(format!("axis {a} is out of range for a {rank}-D input")));
                        }
                        if !axes.contains(&a) {
                            axes.push(a);
                        }
                    }
                    (Kernel::Mean { axes, keep_dims: *keep_dims }, vec![x])
                }
                OpKind::FullyConnected { activation, keep_num_dims } => {
                    let x = activation_input(0)?;
                    let w = float_const(1, "weights")?;
                    let [out_f, _] = w.size()[..] else {
                        return Err(err(format!("its weights have shape {:?}, expected [out, in]", w.size())));
                    };
                    let weight = w.f_to_device(device).map_err(torch_err(name, index))?;
                    let kernel = Kernel::FullyConnected { weight, bias: bias(2, out_f)?, keep_num_dims: *keep_num_dims, activation: *activation };
                    (kernel, vec![x])
                }
                OpKind::Other { .. } => unreachable!("refused above"),
            };
            if tensors[output].dtype != DType::Float32 {
                return Err(err(format!("its output `{}` is {}; only FLOAT32 is supported", tensors[output].name, tensors[output].dtype)));
            }
            available[output] = true;
            steps.push(Step { index, name, kernel, inputs, output, release: Vec::new() });
        }

        for &o in output_ids {
            if !available[o] {
                return Err(TfliteError::Invalid(format!("graph output `{}` is never computed", tensors[o].name)));
            }
            if tensors[o].dtype != DType::Float32 {
                return Err(TfliteError::Invalid(format!("graph output `{}` is {}; only FLOAT32 is supported", tensors[o].name, tensors[o].dtype)));
            }
        }
        for &i in input_ids {
            if tensors[i].dtype != DType::Float32 {
                return Err(TfliteError::Invalid(format!("graph input `{}` is {}; only FLOAT32 is supported", tensors[i].name, tensors[i].dtype)));
            }
        }

        // Release each activation after its last reader (graph outputs are kept).
        let mut last_use: Vec<Option<usize>> = vec![None; n];
        for (s, step) in steps.iter().enumerate() {
            for &i in &step.inputs {
                last_use[i] = Some(s);
            }
        }
        for &o in output_ids {
            last_use[o] = None;
        }
        // ADD may write into an operand nothing reads after it: one that an earlier
        // operator made as a new tensor (not a view of another value, not a graph input or
        // constant), of the output's shape, given once.
        // RESHAPE's result may be a view of its input, so a tensor it reads is not taken.
        let mut fresh = vec![false; n];
        let mut viewed = vec![false; n];
        for step in &steps {
            if matches!(step.kernel, Kernel::Reshape(_)) {
                viewed[step.inputs[0]] = true;
            }
        }
        for step in &steps {
            fresh[step.output] = !viewed[step.output] && matches!(step.kernel, Kernel::Conv { .. } | Kernel::Pointwise { .. } | Kernel::Add { .. } | Kernel::Prelu { .. } | Kernel::MaxPool(_) | Kernel::ResizeBilinear { .. });
        }
        for (s, step) in steps.iter_mut().enumerate() {
            if let Kernel::Add { in_place, .. } = &mut step.kernel {
                let [a, b] = step.inputs[..] else { continue };
                let takes = |i: usize| fresh[i] && last_use[i] == Some(s) && tensors[i].shape == tensors[step.output].shape;
                *in_place = if a == b {
                    None
                } else if takes(a) {
                    Some(0)
                } else if takes(b) {
                    Some(1)
                } else {
                    None
                };
            }
        }
        for (i, last) in last_use.iter().enumerate() {
            if let Some(s) = *last {
                steps[s].release.push(i);
            }
        }

        // Constants read at run time (ADD / PRELU / CONCATENATION operands, graph outputs)
        // go to the device; weights already live in their kernels.
        let mut runtime_const = vec![false; n];
        for step in &steps {
            for &i in &step.inputs {
                runtime_const[i] = true;
            }
        }
        for &o in output_ids {
            runtime_const[o] = true;
        }
        let constants = constants
            .into_iter()
            .enumerate()
            .map(|(i, c)| match c {
                Some(t) if runtime_const[i] => t.f_to_device(device).map(Some).map_err(|e| TfliteError::tensor(&tensors[i].name, e)),
                _ => Ok(None),
            })
            .collect::<Result<Vec<_>, _>>()?;

        Ok(Interpreter { device, tensors, constants, inputs: input_ids.to_vec(), outputs: output_ids.to_vec(), steps })
    }

    /// The device the interpreter runs on.
    pub fn device(&self) -> Device {
        self.device
    }

    /// Runs the graph. Inputs by TFLite tensor name, NHWC f32; returns every graph output,
    /// in the graph's order, with its name.
    ///
    /// Where the model's first dimension of every input is 1, any batch size N >= 1 may be
    /// given (the same for all inputs); outputs then have N in their first dimension.
    /// Inputs on another device are copied to the interpreter's. Outputs are NHWC,
    /// contiguous, on the interpreter's device.
    ///
    /// # Errors
    /// A name the model has no input for, an input given twice or missing, a wrong shape or
    /// dtype (each naming the tensor and both shapes), or an operator failing on the batch
    /// (naming the operator and its index).
    pub fn run(&self, inputs: &[(&str, &Tensor)]) -> Result<Vec<(String, Tensor)>, TfliteError> {
        tch::no_grad(|| self.run_graph(inputs, &mut |_, _| {}))
    }

    /// Runs the graph like [`Interpreter::run`] and times every operator: one
    /// [`StepTime`] per executed operator, in execution order. On an accelerator the
    /// device is synchronised after each operator, so the times are the operators' own.
    ///
    /// # Errors
    /// As [`Interpreter::run`].
    pub fn profile(&self, inputs: &[(&str, &Tensor)]) -> Result<Vec<StepTime>, TfliteError> {
        let mut times = Vec::with_capacity(self.steps.len());
        let device = self.device;
        let mut last = std::time::Instant::now();
        tch::no_grad(|| {
            self.run_graph(inputs, &mut |step: &Step, out: &Tensor| {
                if let Device::Cuda(i) = device {
                    tch::Cuda::synchronize(i as i64);
                }
                let now = std::time::Instant::now();
                let seconds = (now - last).as_secs_f64();
                last = now;
                times.push(StepTime { index: step.index, operator: step.name, output_shape: out.size(), seconds });
            })
        })?;
        Ok(times)
    }

    fn run_graph(&self, given: &[(&str, &Tensor)], after_step: &mut dyn FnMut(&Step, &Tensor)) -> Result<Vec<(String, Tensor)>, TfliteError> {
        let mut values: Vec<Option<Value>> = (0..self.tensors.len()).map(|_| None).collect();
        let mut batch: Option<(String, i64)> = None;
        for &(name, t) in given {
            let Some(&id) = self.inputs.iter().find(|&&i| self.tensors[i].name == name) else {
                return Err(TfliteError::UnknownInput {
                    name: name.to_string(),
                    available: self.inputs.iter().map(|&i| self.tensors[i].name.clone()).collect(),
                });
            };
            if values[id].is_some() {
                return Err(TfliteError::DuplicateInput { name: name.to_string() });
            }
            let expected = &self.tensors[id].shape;
            let found = t.size();
            let batchable = expected.first() == Some(&1);
            let fits = found.len() == expected.len()
                && found.iter().zip(expected).enumerate().all(|(d, (&f, &e))| f == e || (d == 0 && batchable && f >= 1));
            if !fits {
                return Err(TfliteError::InputShape { name: name.to_string(), expected: expected.clone(), found });
            }
            if t.kind() != Kind::Float {
                return Err(TfliteError::InputKind { name: name.to_string(), shape: found, found: t.kind() });
            }
            if batchable {
                match &batch {
                    Some((_, b)) if *b != found[0] => {
                        return Err(TfliteError::BatchMismatch { name: name.to_string(), expected: *b, found: found[0] })
                    }
                    _ => batch = Some((name.to_string(), found[0])),
                }
            }
            let t = t.f_to_device(self.device).map_err(|e| TfliteError::tensor(name, e))?;
            values[id] = Some(Value::natural(t));
        }
        for &i in &self.inputs {
            if values[i].is_none() {
                return Err(TfliteError::MissingInput { name: self.tensors[i].name.clone(), shape: self.tensors[i].shape.clone() });
            }
        }
        let n = batch.map_or(1, |(_, b)| b);

        for step in &self.steps {
            let args = step
                .inputs
                .iter()
                .map(|&i| match (&values[i], &self.constants[i]) {
                    (Some(v), _) => Value { t: v.t.shallow_clone(), nchw: v.nchw },
                    (None, Some(c)) => Value::natural(c.shallow_clone()),
                    // Construction checked that every input is produced before it is read.
                    (None, None) => unreachable!("tensor {i} read before it is computed"),
                })
                .collect::<Vec<_>>();
            let out = eval(step, &args, n)?;
            after_step(step, &out.t);
            let expected = self.batched(&self.tensors[step.output].shape, n);
            let found = out.nhwc_shape();
            if !expected.is_empty() && found != expected {
                let name = &self.tensors[step.output].name;
                return Err(TfliteError::op(step.name, step.index, format!("output `{name}` has shape {found:?}, the model declares {expected:?}")));
            }
            values[step.output] = Some(out);
            for &i in &step.release {
                values[i] = None;
            }
        }

        self.outputs
            .iter()
            .map(|&o| {
                let t = match (&values[o], &self.constants[o]) {
                    (Some(v), _) => v.to_nhwc().and_then(|t| t.f_contiguous()),
                    (None, Some(c)) => c.f_expand(self.batched(&self.tensors[o].shape, n), false).and_then(|t| t.f_contiguous()),
                    (None, None) => unreachable!("graph output {o} is computed (checked at construction)"),
                };
                let t = t.map_err(|e| TfliteError::tensor(&self.tensors[o].name, e))?;
                Ok((self.tensors[o].name.clone(), t))
            })
            .collect()
    }

    /// A declared shape with its leading 1 replaced by the batch size.
    fn batched(&self, shape: &[i64], n: i64) -> Vec<i64> {
        let mut s = shape.to_vec();
        if let Some(first) = s.first_mut() {
            if *first == 1 {
                *first = n;
            }
        }
        s
    }
}

/// Runs one step on its arguments; `n` is the batch size.
fn eval(step: &Step, args: &[Value], n: i64) -> Result<Value, TfliteError> {
    let torch = |e| TfliteError::torch(step.name, step.index, e);
    let err = |message: String| TfliteError::op(step.name, step.index, message);
    let nchw_arg = |k: usize| -> Result<Tensor, TfliteError> {
        args[k].to_nchw().ok_or_else(|| err(format!("input {k} has shape {:?}, expected 4-D", args[k].t.size())))?.map_err(torch)
    };
    let out = match &step.kernel {
        Kernel::Conv { weight, bias, filter, groups, options } => {
            let x = nchw_arg(0)?;
            let (_, _, h, w) = x.size4().map_err(torch)?;
            let (_, top, bottom) = conv_padding(options.padding, h, filter[0], options.stride[0], options.dilation[0])
                .ok_or_else(|| err(format!("a {}x{} filter does not fit the {h}x{w} input", filter[0], filter[1])))?;
            let (_, left, right) = conv_padding(options.padding, w, filter[1], options.stride[1], options.dilation[1])
                .ok_or_else(|| err(format!("a {}x{} filter does not fit the {h}x{w} input", filter[0], filter[1])))?;
            // Symmetric padding goes to the convolution itself; TFLite's asymmetric SAME
            // (the extra cell after) is padded explicitly first.
            let (x, pad) = if top == bottom && left == right {
                (x, [top, left])
            } else {
                (pad_channels_last(&x, [top, bottom, left, right], 0.0).map_err(torch)?, [0, 0])
            };
            let y = x.f_conv2d(weight, bias.as_ref(), options.stride, pad, options.dilation, *groups).map_err(torch)?;
            Value::nchw(activate(y, options.activation).map_err(torch)?).map_err(torch)?
        }
        Kernel::Pointwise { weight, bias, activation } => {
            let x = nchw_arg(0)?;
            let (n, c, h, w) = x.size4().map_err(torch)?;
            // Channels-last memory: the NHWC view is contiguous, one row per pixel.
            let rows = x.f_permute([0, 2, 3, 1]).and_then(|t| t.f_reshape([n * h * w, c])).map_err(torch)?;
            let y = match bias {
                Some(b) => b.f_addmm(&rows, weight),
                None => rows.f_mm(weight),
            }
            .map_err(torch)?;
            let out = weight.size()[1];
            let y = activate(y, *activation).map_err(torch)?;
            Value::nchw(y.f_view([n, h, w, out]).and_then(|t| t.f_permute([0, 3, 1, 2])).map_err(torch)?).map_err(torch)?
        }
        Kernel::MaxPool(options) => {
            let x = nchw_arg(0)?;
            let (_, _, h, w) = x.size4().map_err(torch)?;
            let (_, top, bottom) = conv_padding(options.padding, h, options.filter[0], options.stride[0], 1)
                .ok_or_else(|| err(format!("a {}x{} window does not fit the {h}x{w} input", options.filter[0], options.filter[1])))?;
            let (_, left, right) = conv_padding(options.padding, w, options.filter[1], options.stride[1], 1)
                .ok_or_else(|| err(format!("a {}x{} window does not fit the {h}x{w} input", options.filter[0], options.filter[1])))?;
            // TFLite's SAME pooling skips cells outside the input: pad with -inf, which
            // never wins a max (every window holds at least one real cell).
            let symmetric = top == bottom && left == right && 2 * top <= options.filter[0] && 2 * left <= options.filter[1];
            let (x, pad) = if symmetric {
                (x, [top, left])
            } else {
                (pad_channels_last(&x, [top, bottom, left, right], f64::NEG_INFINITY).map_err(torch)?, [0, 0])
            };
            let y = x.f_max_pool2d(options.filter, options.stride, pad, [1, 1], false).map_err(torch)?;
            Value::nchw(activate(y, options.activation).map_err(torch)?).map_err(torch)?
        }
        Kernel::Add { activation, in_place } => {
            let (a, b, nchw) = broadcast_pair(&args[0], &args[1]).map_err(torch)?.ok_or_else(|| err("operands above 4-D are not supported".into()))?;
            let sum = match in_place {
                // The operand's own storage (broadcast_pair returns views of it).
                Some(k) => {
                    let (mut into, other) = if *k == 0 { (a, b) } else { (b, a) };
                    let _ = into.f_add_(&other).map_err(torch)?;
                    into
                }
                None => a.f_add(&b).map_err(torch)?,
            };
            let y = activate(sum, *activation).map_err(torch)?;
            Value::of(y, nchw).map_err(torch)?
        }
        Kernel::Prelu { channel_alpha: Some(alpha) } if args[0].nchw => {
            // Torch's kernel computes x > 0 ? x : alpha[c] * x, the same values.
            Value::nchw(args[0].t.f_prelu(alpha).map_err(torch)?).map_err(torch)?
        }
        Kernel::Prelu { .. } => {
            let (x, alpha, nchw) = broadcast_pair(&args[0], &args[1]).map_err(torch)?.ok_or_else(|| err("operands above 4-D are not supported".into()))?;
            // TFLite: x >= 0 ? x : alpha * x (see tensorflow/lite/kernels/internal/reference/prelu.h).
            let y = x.f_where_self(&x.f_ge(0.0).map_err(torch)?, &x.f_mul(&alpha).map_err(torch)?).map_err(torch)?;
            Value::of(y, nchw).map_err(torch)?
        }
        Kernel::Logistic => Value::of(args[0].t.f_sigmoid().map_err(torch)?, args[0].nchw).map_err(torch)?,
        Kernel::Dequantize => Value::of(args[0].t.f_to_kind(Kind::Float).map_err(torch)?, args[0].nchw).map_err(torch)?,
        Kernel::Pad(pads) => {
            let x = &args[0];
            // Torch lists (before, after) from the last dimension backwards; padded in
            // the graph's layout (for an NCHW value, its NHWC view), so the memory stays NHWC.
            let list: Vec<i64> = pads.iter().rev().flatten().copied().collect();
            let y = x.to_nhwc().and_then(|t| t.f_constant_pad_nd(list)).map_err(torch)?;
            if x.nchw {
                Value::nchw(y.f_permute([0, 3, 1, 2]).map_err(torch)?).map_err(torch)?
            } else {
                Value::natural(y)
            }
        }
        Kernel::ResizeBilinear { size, align_corners, half_pixel_centers } => {
            let x = nchw_arg(0)?;
            Value::nchw(resize_bilinear_nchw(&x, *size, *align_corners, *half_pixel_centers).map_err(torch)?).map_err(torch)?
        }
        Kernel::Reshape(shape) => {
            let mut shape = shape.clone();
            if n != 1 {
                match shape.first_mut() {
                    Some(first) if *first == 1 => *first = n,
                    _ => return Err(err(format!("the new shape {shape:?} does not start with the batch dimension 1, so a batch of {n} cannot pass"))),
                }
            }
            let x = args[0].to_nhwc().map_err(torch)?;
            Value::natural(x.f_reshape(&shape).map_err(torch)?)
        }
        Kernel::Concatenation { axis, activation } => {
            let any_nchw = args.iter().any(|v| v.nchw);
            let (parts, dim) = if any_nchw && args.iter().all(|v| v.t.dim() == 4) {
                let parts = args.iter().map(|v| v.to_nchw().expect("4-D checked above")).collect::<Result<Vec<_>, _>>().map_err(torch)?;
                (parts, nchw_axis(*axis))
            } else {
                (args.iter().map(Value::to_nhwc).collect::<Result<Vec<_>, _>>().map_err(torch)?, *axis)
            };
            let y = activate(Tensor::f_cat(&parts, dim).map_err(torch)?, *activation).map_err(torch)?;
            Value::of(y, any_nchw && args.iter().all(|v| v.t.dim() == 4)).map_err(torch)?
        }
        Kernel::Mean { axes, keep_dims } => {
            let x = &args[0];
            if x.nchw {
                let dims: Vec<i64> = axes.iter().map(|&a| nchw_axis(a)).collect();
                let y = x.t.f_mean_dim(Some(dims.as_slice()), true, Kind::Float).map_err(torch)?;
                if *keep_dims {
                    Value::nchw(y).map_err(torch)?
                } else {
                    // Back to NHWC order before dropping axes, so the rest keep theirs.
                    let y = y.f_permute([0, 2, 3, 1]).map_err(torch)?;
                    Value::natural(y.f_squeeze_dims(axes.as_slice()).map_err(torch)?)
                }
            } else {
                Value::natural(x.t.f_mean_dim(Some(axes.as_slice()), *keep_dims, Kind::Float).map_err(torch)?)
            }
        }
        Kernel::FullyConnected { weight, bias, keep_num_dims, activation } => {
            let x = args[0].to_nhwc().map_err(torch)?;
            let in_f = weight.size()[1];
            let numel = x.numel() as i64;
            if in_f < 1 || numel % in_f != 0 {
                return Err(err(format!("an input of {numel} values does not split into rows of {in_f}")));
            }
            // TFLite flattens everything but the last `in` values into the batch.
            let y = x.f_reshape([numel / in_f, in_f]).and_then(|x| x.f_linear(weight, bias.as_ref())).map_err(torch)?;
            let y = if *keep_num_dims {
                let mut shape = x.size();
                if shape.last() != Some(&in_f) {
                    return Err(err(format!("keep_num_dims needs the input's last dimension to be {in_f}, it is {shape:?}")));
                }
                *shape.last_mut().expect("checked non-empty") = weight.size()[0];
                y.f_reshape(&shape).map_err(torch)?
            } else {
                y
            };
            Value::natural(activate(y, *activation).map_err(torch)?)
        }
    };
    Ok(out)
}

/// Two operands made broadcast-compatible: both NCHW when either is (lower ranks padded
/// with leading ones, as NumPy broadcasting does, then permuted), else both as they are.
/// `None` when an operand has more than 4 dimensions next to an NCHW one.
fn broadcast_pair(a: &Value, b: &Value) -> Result<Option<(Tensor, Tensor, bool)>, tch::TchError> {
    if a.nchw || b.nchw {
        match (a.broadcast_nchw()?, b.broadcast_nchw()?) {
            (Some(x), Some(y)) => Ok(Some((x, y, true))),
            _ => Ok(None),
        }
    } else {
        Ok(Some((a.t.shallow_clone(), b.t.shallow_clone(), false)))
    }
}


/// Single operators on small hand-made graphs, against values worked out by hand or with
/// plain NHWC torch code. A 1x1 identity convolution in front makes an operator see an
/// NCHW activation, which is how the layout mapping is put to the test.
#[cfg(test)]
mod tests {
    use super::*;
    use crate::tflite::model::{Operator, Padding};

    /// A graph under construction.
    #[derive(Default)]
    struct Graph {
        tensors: Vec<TensorInfo>,
        constants: Vec<Option<Vec<u8>>>,
        inputs: Vec<usize>,
        ops: Vec<Operator>,
    }

    impl Graph {
        fn tensor(&mut self, shape: &[i64], dtype: DType, data: Option<Vec<u8>>) -> usize {
            let name = format!("t{}", self.tensors.len());
            self.tensors.push(TensorInfo { name, shape: shape.to_vec(), dtype });
            self.constants.push(data);
            self.tensors.len() - 1
        }
        fn input(&mut self, shape: &[i64]) -> usize {
            let id = self.tensor(shape, DType::Float32, None);
            self.inputs.push(id);
            id
        }
        fn floats(&mut self, shape: &[i64], values: &[f32]) -> usize {
            self.tensor(shape, DType::Float32, Some(values.iter().flat_map(|v| v.to_le_bytes()).collect()))
        }
        fn ints(&mut self, shape: &[i64], values: &[i32]) -> usize {
            self.tensor(shape, DType::Int32, Some(values.iter().flat_map(|v| v.to_le_bytes()).collect()))
        }
        /// Adds an operator writing a new float32 tensor of `shape`; returns its index.
        fn op(&mut self, kind: OpKind, inputs: &[usize], shape: &[i64]) -> usize {
            let out = self.tensor(shape, DType::Float32, None);
            self.ops.push(Operator { kind, inputs: inputs.iter().map(|&i| Some(i)).collect(), outputs: vec![out] });
            out
        }
        /// A 1x1 convolution with the identity filter: same values, NCHW inside.
        fn identity(&mut self, x: usize) -> usize {
            let shape = self.tensors[x].shape.clone();
            let c = shape[3];
            let eye: Vec<f32> = (0..c * c).map(|k| if k / c == k % c { 1.0 } else { 0.0 }).collect();
            let w = self.floats(&[c, 1, 1, c], &eye);
            let options = ConvOptions { padding: Padding::Valid, stride: [1, 1], dilation: [1, 1], activation: Activation::None };
            self.op(OpKind::Conv2d(options), &[x, w], &shape)
        }
        /// Runs the graph on `inputs` and returns its single output `out`.
        fn run(self, out: usize, inputs: &[&Tensor]) -> Result<Tensor, TfliteError> {
            let names: Vec<String> = self.inputs.iter().map(|&i| self.tensors[i].name.clone()).collect();
            let model = Model::from_parts(self.tensors, self.constants, self.inputs, vec![out], self.ops);
            let net = Interpreter::new(&model, Device::Cpu)?;
            let given: Vec<(&str, &Tensor)> = names.iter().map(String::as_str).zip(inputs.iter().copied()).collect();
            Ok(net.run(&given)?.remove(0).1)
        }
    }

    fn values(t: &Tensor) -> Vec<f32> {
        Vec::<f32>::try_from(t.flatten(0, -1)).unwrap()
    }

    #[track_caller]
    fn assert_close(got: &Tensor, want: &Tensor) {
        assert_eq!(got.size(), want.size(), "shape");
        let err = (got - want).abs().max().double_value(&[]);
        assert!(err < 1e-5, "max error {err}: got {:?}, want {:?}", values(got), values(want));
    }

    fn seeded(shape: &[i64]) -> Tensor {
        let n: i64 = shape.iter().product();
        // Distinct, sign-mixed values in a fixed order.
        let v: Vec<f32> = (0..n).map(|k| ((k * 37 % 101) as f32 - 50.0) / 10.0).collect();
        Tensor::from_slice(&v).reshape(shape)
    }

    /// SAME with stride 2 on an even size pads one cell after only: a 3x3 box filter on a
    /// 4x4 image of ones sums 9, 6, 6, 4 (torch's symmetric padding would give 4, 6, 6, 9).
    #[test]
    fn conv_same_padding_is_asymmetric() {
        let mut g = Graph::default();
        let x = g.input(&[1, 4, 4, 1]);
        let w = g.floats(&[1, 3, 3, 1], &[1.0; 9]);
        let options = ConvOptions { padding: Padding::Same, stride: [2, 2], dilation: [1, 1], activation: Activation::None };
        let y = g.op(OpKind::Conv2d(options), &[x, w], &[1, 2, 2, 1]);
        let out = g.run(y, &[&Tensor::ones([1, 4, 4, 1], (Kind::Float, Device::Cpu))]).unwrap();
        assert_eq!(values(&out), [9.0, 6.0, 6.0, 4.0]);
    }

    /// OHWI filters: output channel o of a 1x1 convolution is sum_i w[o, i] * x[i]; bias and
    /// RELU6 applied after.
    #[test]
    fn conv_filter_layout_bias_and_activation() {
        let mut g = Graph::default();
        let x = g.input(&[1, 1, 2, 2]);
        // w[o][i]: o0 = 1*x0 + 2*x1, o1 = 3*x0 - 1*x1, o2 = 10*x1.
        let w = g.floats(&[3, 1, 1, 2], &[1.0, 2.0, 3.0, -1.0, 0.0, 10.0]);
        let b = g.floats(&[3], &[0.5, 0.0, -1.0]);
        let options = ConvOptions { padding: Padding::Valid, stride: [1, 1], dilation: [1, 1], activation: Activation::Relu6 };
        let y = g.op(OpKind::Conv2d(options), &[x, w, b], &[1, 1, 2, 3]);
        // Pixels (x0, x1) = (1, 2) and (-1, 0.25).
        let input = Tensor::from_slice(&[1f32, 2.0, -1.0, 0.25]).reshape([1, 1, 2, 2]);
        let out = g.run(y, &[&input]).unwrap();
        // (5.5, 1, 19 -> 6) and (-0.5 -> 0, -3.25 -> 0, 1.5).
        assert_eq!(values(&out), [5.5, 1.0, 6.0, 0.0, 0.0, 1.5]);
    }

    /// DEPTHWISE_CONV_2D with multiplier 2: output channel c * 2 + m uses filter channel
    /// c * 2 + m on input channel c.
    #[test]
    fn depthwise_channel_order() {
        let mut g = Graph::default();
        let x = g.input(&[1, 1, 1, 2]);
        let w = g.floats(&[1, 1, 1, 4], &[1.0, 10.0, 100.0, 1000.0]);
        let options = ConvOptions { padding: Padding::Same, stride: [1, 1], dilation: [1, 1], activation: Activation::None };
        let y = g.op(OpKind::DepthwiseConv2d { options, depth_multiplier: 2 }, &[x, w], &[1, 1, 1, 4]);
        let out = g.run(y, &[&Tensor::from_slice(&[2f32, 3.0]).reshape([1, 1, 1, 2])]).unwrap();
        assert_eq!(values(&out), [2.0, 20.0, 300.0, 3000.0]);
    }

    /// SAME max pooling ignores padded cells: the corner window of a negative image holds
    /// one real cell, whose value (not 0) is the result.
    #[test]
    fn max_pool_same_ignores_padding() {
        let mut g = Graph::default();
        let x = g.input(&[1, 3, 3, 1]);
        let options = PoolOptions { padding: Padding::Same, stride: [2, 2], filter: [2, 2], activation: Activation::None };
        let y = g.op(OpKind::MaxPool2d(options), &[x], &[1, 2, 2, 1]);
        let image = Tensor::from_slice(&[-1f32, -2., -3., -4., -5., -6., -7., -8., -9.]).reshape([1, 3, 3, 1]);
        let out = g.run(y, &[&image]).unwrap();
        assert_eq!(values(&out), [-1.0, -3.0, -7.0, -9.0]);
    }

    /// MEAN over every axis set, with and without keep_dims, on an NCHW activation: the
    /// same as torch's mean over the NHWC axes.
    #[test]
    fn mean_axes_follow_nhwc() {
        let shape = [2i64, 3, 4, 5];
        let x = seeded(&shape);
        for axes in [vec![1, 2], vec![1], vec![2], vec![3], vec![-1], vec![0, 3], vec![2, 1]] {
            for keep_dims in [false, true] {
                let nhwc: Vec<i64> = axes.iter().map(|&a| if a < 0 { a + 4 } else { a }).collect();
                let want = x.mean_dim(nhwc.as_slice(), keep_dims, Kind::Float);
                let mut g = Graph::default();
                let input = g.input(&shape);
                let id = g.identity(input);
                let a = g.ints(&[axes.len() as i64], &axes.iter().map(|&a| a as i32).collect::<Vec<_>>());
                let y = g.op(OpKind::Mean { keep_dims }, &[id, a], &want.size());
                let out = g.run(y, &[&x]).unwrap();
                assert_close(&out, &want);
            }
        }
    }

    /// PAD's NHWC paddings on an NCHW activation.
    #[test]
    fn pad_follows_nhwc() {
        let shape = [1i64, 2, 3, 2];
        let x = seeded(&shape);
        let mut g = Graph::default();
        let input = g.input(&shape);
        let id = g.identity(input);
        let p = g.ints(&[4, 2], &[0, 0, 1, 2, 0, 1, 1, 0]);
        let y = g.op(OpKind::Pad, &[id, p], &[1, 5, 4, 3]);
        let out = g.run(y, &[&x]).unwrap();
        // Torch's pad list runs from the last NHWC dimension backwards.
        assert_close(&out, &x.constant_pad_nd([1, 0, 0, 1, 1, 2, 0, 0]));
    }

    /// CONCATENATION of an NCHW and an NHWC operand along channels (axis -1) and height.
    #[test]
    fn concatenation_axes_follow_nhwc() {
        for (axis, b_shape, out_shape) in [(-1, [1i64, 3, 4, 2], [1i64, 3, 4, 7]), (1, [1, 2, 4, 5], [1, 5, 4, 5])] {
            let a = seeded(&[1, 3, 4, 5]);
            let b = seeded(&b_shape) * 2.0;
            let mut g = Graph::default();
            let ia = g.input(&[1, 3, 4, 5]);
            let ib = g.input(&b_shape);
            let id = g.identity(ia);
            let y = g.op(OpKind::Concatenation { axis, activation: Activation::None }, &[id, ib], &out_shape);
            let out = g.run(y, &[&a, &b]).unwrap();
            let dim = i64::from(if axis < 0 { axis + 4 } else { axis });
            assert_close(&out, &Tensor::cat(&[&a, &b], dim));
        }
    }

    /// RESHAPE and FULLY_CONNECTED read the NHWC element order, whatever the layout inside.
    #[test]
    fn reshape_and_fully_connected_see_nhwc_order() {
        let shape = [1i64, 2, 3, 4];
        let x = seeded(&shape);
        let weights = seeded(&[5, 24]) / 7.0;
        let mut g = Graph::default();
        let input = g.input(&shape);
        let id = g.identity(input);
        let new_shape = g.ints(&[2], &[1, 24]);
        let flat = g.op(OpKind::Reshape { new_shape: None }, &[id, new_shape], &[1, 24]);
        let w = g.floats(&[5, 24], &values(&weights));
        let y = g.op(OpKind::FullyConnected { activation: Activation::None, keep_num_dims: false }, &[flat, w], &[1, 5]);
        let out = g.run(y, &[&x]).unwrap();
        assert_close(&out, &x.reshape([1, 24]).matmul(&weights.tr()));
    }

    /// ADD and PRELU broadcast lower-rank operands against NCHW activations as NumPy would
    /// against NHWC ones.
    #[test]
    fn broadcasting_follows_nhwc() {
        let shape = [1i64, 3, 4, 5];
        let x = seeded(&shape);
        for c_shape in [vec![5i64], vec![1, 1, 5], vec![4, 1], vec![3, 1, 1], vec![1, 3, 4, 5]] {
            let c = seeded(&c_shape) / 3.0;
            for prelu in [false, true] {
                let mut g = Graph::default();
                let input = g.input(&shape);
                let id = g.identity(input);
                let k = g.floats(&c_shape, &values(&c));
                let kind = if prelu { OpKind::Prelu } else { OpKind::Add { activation: Activation::None } };
                let y = g.op(kind, &[id, k], &shape);
                let out = g.run(y, &[&x]).unwrap();
                let want = if prelu { x.where_self(&x.ge(0.0), &(&x * &c)) } else { &x + &c };
                assert_close(&out, &want);
            }
        }
    }

    /// ADD writes into an operand's storage only where nothing reads that operand later:
    /// not a graph input, not a value read again, not one a RESHAPE's view shares.
    #[test]
    fn in_place_add_leaves_every_other_value_intact() {
        let shape = [1i64, 2, 2, 3];
        let x = seeded(&shape);
        let before = x.copy();
        let mut g = Graph::default();
        let input = g.input(&shape);
        let add = |g: &mut Graph, a: usize, b: usize| g.op(OpKind::Add { activation: Activation::None }, &[a, b], &shape);
        let c1 = g.identity(input);
        let s1 = add(&mut g, c1, input); // 2x; c1 is read again below
        let s2 = add(&mut g, c1, s1); // 3x
        let c2 = g.identity(input);
        let r = g.op(OpKind::Reshape { new_shape: Some(shape.iter().map(|&d| d as i32).collect()) }, &[c2], &shape); // x, may view c2
        let a3 = add(&mut g, c2, input); // 2x; must not write into c2
        let t = add(&mut g, s2, a3); // 5x
        let out = add(&mut g, t, r); // 6x
        let twice = add(&mut g, out, out); // the same operand twice: 12x
        let y = g.run(twice, &[&x]).unwrap();
        assert_close(&y, &(&x * 12.0));
        assert_close(&x, &before);
    }

    /// A batch passes through RESHAPE when its target starts with 1, and is refused when it
    /// does not.
    #[test]
    fn reshape_carries_the_batch_only_from_a_leading_one() {
        for (target, ok) in [(vec![1, 6], true), (vec![1, -1], true), (vec![6, 1], false)] {
            let mut g = Graph::default();
            let input = g.input(&[1, 2, 3]);
            let y = g.op(OpKind::Reshape { new_shape: Some(target.clone()) }, &[input], &[target[0].max(1) as i64, 6 / target[0].max(1) as i64]);
            let x = seeded(&[3, 2, 3]);
            match g.run(y, &[&x]) {
                Ok(out) => {
                    assert!(ok, "{target:?} should refuse a batch");
                    assert_close(&out, &x.reshape([3, 6]));
                }
                Err(e) => {
                    assert!(!ok, "{target:?}: {e}");
                    assert!(e.to_string().contains("cannot pass"), "{e}");
                }
            }
        }
    }

    /// libtorch refusing an operation is an error naming the operator, on one line (without
    /// libtorch's C++ stack).
    #[test]
    fn a_torch_failure_is_one_line_naming_the_operator() {
        let mut g = Graph::default();
        let a = g.input(&[1, 2]);
        let b = g.input(&[1, 3]);
        let y = g.op(OpKind::Add { activation: Activation::None }, &[a, b], &[1, 3]);
        let (x2, x3) = (Tensor::zeros([1, 2], (Kind::Float, Device::Cpu)), Tensor::zeros([1, 3], (Kind::Float, Device::Cpu)));
        let text = g.run(y, &[&x2, &x3]).unwrap_err().to_string();
        assert!(text.starts_with("ADD at index 0 failed: "), "{text}");
        assert!(text.contains("size of tensor"), "{text}");
        assert_eq!(text.lines().count(), 1, "{text}");
    }

    /// An operator reading a tensor nothing computes is refused when the graph is prepared.
    #[test]
    fn a_dangling_input_is_refused() {
        let mut g = Graph::default();
        let x = g.input(&[1, 2]);
        let ghost = g.tensor(&[1, 2], DType::Float32, None);
        let y = g.op(OpKind::Add { activation: Activation::None }, &[x, ghost], &[1, 2]);
        let err = g.run(y, &[&Tensor::zeros([1, 2], (Kind::Float, Device::Cpu))]).unwrap_err();
        assert_eq!(err.to_string(), "ADD at index 0: its input `t1` is neither a graph input, a constant nor an earlier operator's output");
    }
}
