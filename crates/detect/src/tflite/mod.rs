//! A reader for TFLite models (`.tflite` flatbuffers) and an executor that runs their
//! float graphs on libtorch with TFLite's semantics, NHWC at the graph boundary.
//!
//! It implements the operators of MediaPipe's palm detector and hand landmark model:
//! DEQUANTIZE (float16 weights), CONV_2D, DEPTHWISE_CONV_2D, PRELU, ADD, MAX_POOL_2D,
//! PAD, RESIZE_BILINEAR, RESHAPE, CONCATENATION, MEAN, FULLY_CONNECTED and LOGISTIC, with
//! the fused activations NONE, RELU, RELU_N1_TO_1, RELU6 and TANH. Any other operator,
//! option or tensor type is an error naming it, when the model is prepared.
//! The official LiteRT interpreter's outputs on both models are the reference of the
//! crate's parity tests (within 1e-4 of each output's largest magnitude).
//!
//! # Modules
//! - [`model`]: [`Model`], the parsed and checked main subgraph ([`TensorInfo`],
//!   [`Operator`], [`OpKind`] with its options).
//! - [`interpreter`]: [`Interpreter`], the graph prepared for a `tch::Device`.
//! - `kernels`: TFLite's padding ([`conv_padding`]) and bilinear-resize arithmetic.
//! - `schema`: the flatbuffer tables read, each verified before it is read.
//! - [`error`]: the error type, [`TfliteError`], naming the file, tensor or operator at fault.
//!
//! ```no_run
//! use detect::tflite::{Interpreter, Model};
//! use tch::{Device, Kind, Tensor};
//! let model = Model::read(std::path::Path::new("palm_detection_full.tflite"))?;
//! assert_eq!(model.inputs()[0].shape, [1, 192, 192, 3]);
//! let net = Interpreter::new(&model, Device::Cpu)?;
//! // Two images at once: the batch dimension may be any size where the model has 1.
//! let images = Tensor::zeros([2, 192, 192, 3], (Kind::Float, Device::Cpu));
//! for (name, t) in net.run(&[("input_1", &images)])? {
//!     println!("{name}: {:?}", t.size()); // Identity: [2, 2016, 18], Identity_1: [2, 2016, 1]
//! }
//! # Ok::<(), detect::tflite::TfliteError>(())
//! ```

pub mod error;
pub mod interpreter;
mod kernels;
pub mod model;
mod schema;

pub use error::TfliteError;
pub use interpreter::{Interpreter, StepTime};
pub use kernels::conv_padding;
pub use model::{builtin_name, Activation, ConvOptions, DType, Model, OpKind, Operator, Padding, PoolOptions, TensorInfo};
