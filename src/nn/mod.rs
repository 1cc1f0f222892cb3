//! The shared tract helper: every ONNX network in navcam (the direction classifier, the floor
//! segmenter) is loaded, checked and optimised once through [`Net`], then run frame after frame
//! through one reusable [`tract_onnx::prelude::SimpleState`] with a preallocated input tensor.
//!
//! Loading follows tract 0.23: `onnx().model_for_read(..)`, a fixed input fact
//! (`with_input_fact`), `into_optimized()`, `into_runnable()`. A missing file, bytes that are not
//! ONNX, a graph tract cannot run, or a model whose input or output shape is not the one the
//! caller expects each give a distinct [`NnError`] naming the file.
//!
//! [`Net::metadata`] gives the model's ONNX `metadata_props` (the classifier reads how its input
//! was made from them).
//!
//! [`Net::ops`] describes the optimised graph (op names and datum types), so tests can check that
//! an int8 model really runs on tract's integer kernels (QDQ-format models, for instance, load
//! but are computed in float).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use thiserror::Error;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// Why a network could not be loaded or run; each names the model file.
#[derive(Debug, Error)]
pub enum NnError {
    /// The file could not be read (missing, unreadable). The I/O error is part of the message
    /// (not a `source`), so that a report of the whole chain names it once.
    #[error("cannot read model {path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The bytes are not a model tract can parse.
    #[error("model {path} is not a valid ONNX model: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    /// The model's input is not what navcam feeds it.
    #[error(
        "model {path} has input {found}, but navcam feeds one f32 tensor of shape {expected:?}"
    )]
    InputShape {
        path: PathBuf,
        expected: Vec<usize>,
        found: String,
    },
    /// The model's output is not what navcam reads.
    #[error(
        "model {path} has output {found}, but navcam expects one f32 tensor of shape {expected:?}"
    )]
    OutputShape {
        path: PathBuf,
        expected: Vec<usize>,
        found: String,
    },
    /// The graph parsed but tract cannot type or optimise it (unsupported ops, for instance).
    #[error("model {path} cannot be prepared for tract: {reason}")]
    Unsupported { path: PathBuf, reason: String },
    /// Inference failed at run time.
    #[error("model {path}: inference failed: {reason}")]
    Run { path: PathBuf, reason: String },
}

/// One node of the optimised graph: its name, operator and the datum types it reads and writes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OpInfo {
    pub node: String,
    pub op: String,
    pub inputs: Vec<DatumType>,
    pub outputs: Vec<DatumType>,
}

impl OpInfo {
    /// A convolution or matrix product whose operands are 8-bit integers: the node runs on
    /// tract's int8 kernels.
    pub fn is_int8_compute(&self) -> bool {
        let op = self.op.to_ascii_lowercase();
        let compute = ["conv", "matmul", "mmm", "einsum", "gemm"]
            .iter()
            .any(|k| op.contains(k));
        compute && self.inputs.iter().any(|dt| is_8bit_int(*dt))
    }

    /// A convolution or matrix product computed on floats.
    pub fn is_float_compute(&self) -> bool {
        let op = self.op.to_ascii_lowercase();
        let compute = ["conv", "matmul", "mmm", "einsum", "gemm"]
            .iter()
            .any(|k| op.contains(k));
        compute && !self.inputs.iter().any(|dt| is_8bit_int(*dt))
    }
}

fn is_8bit_int(dt: DatumType) -> bool {
    dt.unquantized() == DatumType::I8 || dt.unquantized() == DatumType::U8
}

type Plan = Arc<TypedSimplePlan>;
type State = TypedSimpleState;

/// A loaded, optimised network with one f32 input and one f32 output of fixed shapes.
pub struct Net {
    path: PathBuf,
    state: State,
    input: Arc<Tensor>,
    input_shape: Vec<usize>,
    output: Vec<f32>,
    ops: Vec<OpInfo>,
    /// The model's `metadata_props` (key, value), in file order.
    metadata: Vec<(String, String)>,
}

impl std::fmt::Debug for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Net")
            .field("path", &self.path)
            .field("input_shape", &self.input_shape)
            .field("output_len", &self.output.len())
            .field("nodes", &self.ops.len())
            .finish()
    }
}

/// Where a model file named by a relative path is: the path itself when it exists from the
/// working directory (or is absolute), else the first existing one of the same relative path
/// under the executable's directory and its two parents (`/opt/navcam/bin/navcam` finds
/// `/opt/navcam/models/..`, `target/release/navcam` the source tree's `models/..`) and under the
/// source tree navcam was built from. When none exists, the path as given (errors name it).
pub fn locate(path: &Path) -> PathBuf {
    if path.is_absolute() || path.exists() {
        return path.to_owned();
    }
    let exe = std::env::current_exe().ok();
    let exe_dirs = exe.iter().flat_map(|e| e.ancestors().skip(1).take(3));
    exe_dirs
        .map(|d| d.join(path))
        .chain(std::iter::once(
            Path::new(env!("CARGO_MANIFEST_DIR")).join(path),
        ))
        .find(|p| p.exists())
        .unwrap_or_else(|| path.to_owned())
}

fn fmt_inference_fact(f: &InferenceFact) -> String {
    format!("{f:?}")
}

impl Net {
    /// Loads the ONNX model at `path`, fixes its input to `input_shape` (f32), optimises it and
    /// checks that its single output has `output_shape`.
    pub fn load(
        path: &Path,
        input_shape: &[usize],
        output_shape: &[usize],
    ) -> Result<Net, NnError> {
        let path = &locate(path);
        let bytes = std::fs::read(path).map_err(|error| NnError::Io {
            path: path.to_owned(),
            error,
        })?;
        Self::from_bytes(path, &bytes, input_shape, output_shape)
    }

    /// As [`Net::load`], from the model's bytes; `path` names the model in errors.
    pub fn from_bytes(
        path: &Path,
        bytes: &[u8],
        input_shape: &[usize],
        output_shape: &[usize],
    ) -> Result<Net, NnError> {
        let corrupt = |e: TractError| NnError::Corrupt {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        };
        let unsupported = |e: TractError| NnError::Unsupported {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        };
        let input_err = |found: String| NnError::InputShape {
            path: path.to_owned(),
            expected: input_shape.to_vec(),
            found,
        };
        let onnx = tract_onnx::onnx();
        let proto = onnx
            .proto_model_for_read(&mut &bytes[..])
            .map_err(corrupt)?;
        let metadata = proto
            .metadata_props
            .iter()
            .map(|e| (e.key.clone(), e.value.clone()))
            .collect();
        let mut model = onnx.model_for_proto_model(&proto).map_err(corrupt)?;
        let n_in = model.inputs.len();
        if n_in != 1 {
            return Err(input_err(format!("{n_in} inputs")));
        }
        // A model that declares a concrete input shape must declare ours.
        let declared = model.input_fact(0).map_err(corrupt)?.clone();
        if let Ok(Some(dims)) = declared.shape.as_concrete_finite()
            && dims.as_slice() != input_shape
        {
            return Err(input_err(fmt_inference_fact(&declared)));
        }
        if let Some(dt) = declared.datum_type.concretize()
            && dt != f32::datum_type()
        {
            return Err(input_err(fmt_inference_fact(&declared)));
        }
        if model.outputs.len() != 1 {
            return Err(NnError::OutputShape {
                path: path.to_owned(),
                expected: output_shape.to_vec(),
                found: format!("{} outputs", model.outputs.len()),
            });
        }
        model = model
            .with_input_fact(0, f32::fact(input_shape).into())
            .map_err(|e| input_err(format!("{e:#}")))?;
        let typed = model.into_typed().map_err(|e| {
            // A typing failure right after fixing the input is almost always a shape clash.
            let reason = format!("{e:#}");
            if declared.shape.as_concrete_finite().ok().flatten().is_none() {
                input_err(reason)
            } else {
                NnError::Unsupported {
                    path: path.to_owned(),
                    reason,
                }
            }
        })?;
        let out_fact = typed.output_fact(0).map_err(unsupported)?.clone();
        let out_ok = out_fact.datum_type == f32::datum_type()
            && out_fact.shape.as_concrete() == Some(output_shape);
        if !out_ok {
            return Err(NnError::OutputShape {
                path: path.to_owned(),
                expected: output_shape.to_vec(),
                found: format!("{out_fact:?}"),
            });
        }
        let plan: Plan = typed
            .into_optimized()
            .map_err(unsupported)?
            .into_runnable()
            .map_err(unsupported)?;
        let ops = describe(plan.model());
        let state = plan.spawn().map_err(unsupported)?;
        let input = Arc::new(Tensor::zero::<f32>(input_shape).map_err(unsupported)?);
        let output = vec![0.0; output_shape.iter().product()];
        Ok(Net {
            path: path.to_owned(),
            state,
            input,
            input_shape: input_shape.to_vec(),
            output,
            ops,
            metadata,
        })
    }

    /// The value of the model's ONNX `metadata_props` entry `key`, if it has one.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The model file this net came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The fixed input shape.
    pub fn input_shape(&self) -> &[usize] {
        &self.input_shape
    }

    /// The optimised graph, node by node.
    pub fn ops(&self) -> &[OpInfo] {
        &self.ops
    }

    /// The preallocated input tensor's data (row-major, [`Net::input_shape`]), to be filled
    /// before [`Net::run`].
    pub fn input_mut(&mut self) -> &mut [f32] {
        // The state drops its reference to the input at the end of every run, so the tensor is
        // ours again; should it not be, start from a fresh one rather than fail.
        if Arc::get_mut(&mut self.input).is_none() {
            self.input = Arc::new(
                Tensor::zero::<f32>(&self.input_shape).expect("input shape was valid at load"),
            );
        }
        Arc::get_mut(&mut self.input)
            .expect("exclusive after replacement")
            .to_plain_array_view_mut::<f32>()
            .ok()
            .and_then(|v| v.into_slice())
            .expect("an f32 tensor made by Tensor::zero is contiguous host memory")
    }

    /// Runs the network on the current input; returns the output (row-major).
    pub fn run(&mut self) -> Result<&[f32], NnError> {
        let run_err = |e: TractError, path: &Path| NnError::Run {
            path: path.to_owned(),
            reason: format!("{e:#}"),
        };
        let input = TValue::from_const(self.input.clone());
        let outputs = self
            .state
            .run(tvec![input])
            .map_err(|e| run_err(e, &self.path))?;
        let out = outputs
            .first()
            .ok_or_else(|| run_err(anyhow::anyhow!("no output"), &self.path))?;
        let view = out.try_as_plain_ram().map_err(|e| run_err(e, &self.path))?;
        let data = view.as_slice::<f32>().map_err(|e| run_err(e, &self.path))?;
        if data.len() != self.output.len() {
            return Err(run_err(
                anyhow::anyhow!(
                    "output has {} values, expected {}",
                    data.len(),
                    self.output.len()
                ),
                &self.path,
            ));
        }
        self.output.copy_from_slice(data);
        Ok(&self.output)
    }
}

fn describe(model: &TypedModel) -> Vec<OpInfo> {
    let dt = |o: &OutletId| {
        model
            .outlet_fact(*o)
            .map(|f| f.datum_type)
            .unwrap_or(DatumType::Bool)
    };
    model
        .nodes()
        .iter()
        .map(|n| OpInfo {
            node: n.name.clone(),
            op: n.op.name().to_string(),
            inputs: n.inputs.iter().map(dt).collect(),
            outputs: (0..n.outputs.len())
                .map(|slot| dt(&OutletId::new(n.id, slot)))
                .collect(),
        })
        .collect()
}
