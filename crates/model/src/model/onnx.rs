//! ONNX export of a trained DT-FCN: the network as a standard ONNX `ModelProto` (IR 8, opset 17),
//! with its [`ModelCard`] in `metadata_props`.
//!
//! The protobuf is written by hand ([`Proto`]): a model is a handful of message types, and the
//! field numbers below are those of `onnx/onnx.proto` (they never change once released).
//!
//! # The graph
//! Input `motion_image`, float `[1, 3, H, frames]` (`frames` dynamic): the motion image's R, G, B
//! planes, rows top to bottom, values 0..255, i.e. exactly [`super::dtfcn::image_input`] with a
//! batch axis in front. Then:
//!
//! | step | ONNX | shape |
//! |---|---|---|
//! | hidden layer 0 | `Conv` kernel `[64, 3, H, w]`, pads `[0, p, 0, p]`, then `Relu` | `[1, 64, 1, T]` |
//! | hidden layer l | `Conv` kernel `[c_out, c_in, 1, w]`, dilations `[1, w^l]`, then `Relu` | `[1, c, 1, T]` |
//! | NormReLU + classifier | `Conv` 1 × 1 without bias, `Transpose`, `Squeeze`, then `/ (m + 1e-5)`, `+ b` | `[1, T, C]` |
//! | output | `Softmax(axis 2)` | `[1, T, C]` |
//!
//! NormReLU's `h / (m + ε)` is applied after the (linear) classifier, to its C logits instead of
//! the 512 activations: the same function, a pass over the widest tensor cheaper.
//! `m = norm_max` when `norm_max ≥ 0`, else the take's maximum, `ReduceMax(frame_max)`.
//!
//! Outputs: `probabilities` `[1, frames, C]` (frame-major) and `frame_max` `[1, frames]`, the
//! largest last-hidden-layer activation of each frame. `norm_max` is a second graph input `[1]`
//! backed by an initializer of −1 ("not given"): a caller that runs a long take in chunks finds the
//! take's true NormReLU maximum from `frame_max` over all chunks, then reruns each chunk with it,
//! which gives the whole-take result exactly ([`super::runtime`]).
//!
//! # Example
//! ```no_run
//! use motionlake_model::model::{onnx, Architecture, DtFcn};
//! # fn card() -> motionlake_model::model::ModelCard { unimplemented!() }
//! let net = DtFcn::new(Architecture::thesis(3, 10), 7).unwrap();
//! let bytes = onnx::export(&net.into(), &card()).unwrap();
//! std::fs::write("model.onnx", bytes).unwrap();
//! ```
#![deny(missing_docs)]

use super::dtfcn::{DtFcn, NORM_EPSILON};
use super::graph::{GraphNet, Op, CHANNEL_NORM_EPSILON};
use super::net::Model;
use super::{ModelCard, ModelError};

/// ONNX IR version written (ONNX 1.10+; every ONNX Runtime since 1.10 reads it).
pub const IR_VERSION: i64 = 8;
/// Opset of the default domain (ReduceMax still takes `axes` as an attribute here).
pub const OPSET: i64 = 17;
/// Name of the image input.
pub const INPUT: &str = "motion_image";
/// Name of the overridable NormReLU maximum input (`[1]`, default −1 = use the take's own).
pub const NORM_MAX: &str = "norm_max";
/// Name of the probabilities output `[1, frames, C]`.
pub const PROBABILITIES: &str = "probabilities";
/// Name of the per-frame maximum output `[1, frames]` of the last hidden layer.
pub const FRAME_MAX: &str = "frame_max";
/// The symbolic frame dimension.
pub const FRAMES_DIM: &str = "frames";
/// Prefix of every metadata key motionlake writes.
pub const METADATA_PREFIX: &str = "motionlake.";
/// Metadata key holding the whole card as JSON (what inference reads back).
pub const CARD_KEY: &str = "motionlake.card";

// onnx.proto field numbers.
mod field {
    pub const MODEL_IR_VERSION: u32 = 1;
    pub const MODEL_PRODUCER_NAME: u32 = 2;
    pub const MODEL_PRODUCER_VERSION: u32 = 3;
    pub const MODEL_DOMAIN: u32 = 4;
    pub const MODEL_DOC_STRING: u32 = 6;
    pub const MODEL_GRAPH: u32 = 7;
    pub const MODEL_OPSET_IMPORT: u32 = 8;
    pub const MODEL_METADATA_PROPS: u32 = 14;
    pub const OPSET_DOMAIN: u32 = 1;
    pub const OPSET_VERSION: u32 = 2;
    pub const ENTRY_KEY: u32 = 1;
    pub const ENTRY_VALUE: u32 = 2;
    pub const GRAPH_NODE: u32 = 1;
    pub const GRAPH_NAME: u32 = 2;
    pub const GRAPH_INITIALIZER: u32 = 5;
    pub const GRAPH_DOC_STRING: u32 = 10;
    pub const GRAPH_INPUT: u32 = 11;
    pub const GRAPH_OUTPUT: u32 = 12;
    pub const NODE_INPUT: u32 = 1;
    pub const NODE_OUTPUT: u32 = 2;
    pub const NODE_NAME: u32 = 3;
    pub const NODE_OP_TYPE: u32 = 4;
    pub const NODE_ATTRIBUTE: u32 = 5;
    pub const ATTR_NAME: u32 = 1;
    pub const ATTR_F: u32 = 2;
    pub const ATTR_I: u32 = 3;
    pub const ATTR_S: u32 = 4;
    pub const ATTR_INTS: u32 = 8;
    pub const ATTR_TYPE: u32 = 20;
    pub const TENSOR_DIMS: u32 = 1;
    pub const TENSOR_DATA_TYPE: u32 = 2;
    pub const TENSOR_NAME: u32 = 8;
    pub const TENSOR_RAW_DATA: u32 = 9;
    pub const VALUE_INFO_NAME: u32 = 1;
    pub const VALUE_INFO_TYPE: u32 = 2;
    pub const TYPE_TENSOR_TYPE: u32 = 1;
    pub const TENSOR_TYPE_ELEM_TYPE: u32 = 1;
    pub const TENSOR_TYPE_SHAPE: u32 = 2;
    pub const SHAPE_DIM: u32 = 1;
    pub const DIM_VALUE: u32 = 1;
    pub const DIM_PARAM: u32 = 2;
    // AttributeProto.AttributeType
    pub const ATTR_TYPE_FLOAT: i64 = 1;
    pub const ATTR_TYPE_INT: i64 = 2;
    pub const ATTR_TYPE_INTS: i64 = 7;
    pub const ATTR_TYPE_STRING: i64 = 3;
}

/// TensorProto.DataType `FLOAT`.
pub const ELEM_FLOAT: i64 = 1;
/// TensorProto.DataType `INT64`.
pub const ELEM_INT64: i64 = 7;

/// A protobuf message being written: fields appended in order (proto3 wire format).
#[derive(Debug, Default, Clone)]
pub struct Proto {
    buf: Vec<u8>,
}

impl Proto {
    /// An empty message.
    pub fn new() -> Proto {
        Proto::default()
    }

    /// The encoded bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.buf.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.buf.push(v as u8);
    }

    fn key(&mut self, field: u32, wire: u64) {
        self.varint((u64::from(field) << 3) | wire);
    }

    /// An `int32`/`int64`/enum field (varint; negatives as 10-byte two's complement).
    pub fn int(&mut self, field: u32, v: i64) -> &mut Proto {
        self.key(field, 0);
        self.varint(v as u64);
        self
    }

    /// A `float` field (fixed 32-bit).
    pub fn float(&mut self, field: u32, v: f32) -> &mut Proto {
        self.key(field, 5);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `bytes` field.
    pub fn bytes(&mut self, field: u32, b: &[u8]) -> &mut Proto {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.buf.extend_from_slice(b);
        self
    }

    /// A `string` field.
    pub fn string(&mut self, field: u32, s: &str) -> &mut Proto {
        self.bytes(field, s.as_bytes())
    }

    /// A packed `repeated int64` field.
    pub fn packed_ints(&mut self, field: u32, v: &[i64]) -> &mut Proto {
        let mut p = Proto::new();
        for &x in v {
            p.varint(x as u64);
        }
        self.bytes(field, &p.buf)
    }

    /// An embedded message field, written by `f`.
    pub fn message(&mut self, field: u32, f: impl FnOnce(&mut Proto)) -> &mut Proto {
        let mut p = Proto::new();
        f(&mut p);
        self.bytes(field, &p.buf)
    }
}

/// One dimension of a declared tensor shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim<'a> {
    /// A fixed size.
    Value(i64),
    /// A named dynamic size.
    Param(&'a str),
}

/// A node attribute.
#[derive(Debug, Clone, Copy)]
pub enum Attr<'a> {
    /// `INT`.
    Int(&'a str, i64),
    /// `INTS`.
    Ints(&'a str, &'a [i64]),
    /// `FLOAT`.
    Float(&'a str, f32),
    /// `STRING`.
    Str(&'a str, &'a str),
}

/// Writes a `ValueInfoProto` (a graph input or output): a tensor of `elem` type and `shape`.
pub fn value_info(p: &mut Proto, name: &str, elem: i64, shape: &[Dim<'_>]) {
    p.string(field::VALUE_INFO_NAME, name);
    p.message(field::VALUE_INFO_TYPE, |t| {
        t.message(field::TYPE_TENSOR_TYPE, |tt| {
            tt.int(field::TENSOR_TYPE_ELEM_TYPE, elem);
            tt.message(field::TENSOR_TYPE_SHAPE, |s| {
                for d in shape {
                    s.message(field::SHAPE_DIM, |dm| match *d {
                        Dim::Value(v) => {
                            dm.int(field::DIM_VALUE, v);
                        }
                        Dim::Param(n) => {
                            dm.string(field::DIM_PARAM, n);
                        }
                    });
                }
            });
        });
    });
}

/// Writes a `NodeProto`.
pub fn node(p: &mut Proto, name: &str, op: &str, inputs: &[&str], outputs: &[&str], attrs: &[Attr<'_>]) {
    for i in inputs {
        p.string(field::NODE_INPUT, i);
    }
    for o in outputs {
        p.string(field::NODE_OUTPUT, o);
    }
    p.string(field::NODE_NAME, name);
    p.string(field::NODE_OP_TYPE, op);
    for a in attrs {
        p.message(field::NODE_ATTRIBUTE, |m| match *a {
            Attr::Int(n, v) => {
                m.string(field::ATTR_NAME, n).int(field::ATTR_I, v).int(field::ATTR_TYPE, field::ATTR_TYPE_INT);
            }
            Attr::Ints(n, v) => {
                m.string(field::ATTR_NAME, n).packed_ints(field::ATTR_INTS, v).int(field::ATTR_TYPE, field::ATTR_TYPE_INTS);
            }
            Attr::Float(n, v) => {
                m.string(field::ATTR_NAME, n).float(field::ATTR_F, v).int(field::ATTR_TYPE, field::ATTR_TYPE_FLOAT);
            }
            Attr::Str(n, v) => {
                m.string(field::ATTR_NAME, n).string(field::ATTR_S, v).int(field::ATTR_TYPE, field::ATTR_TYPE_STRING);
            }
        });
    }
}

/// Writes a float `TensorProto` (little-endian `raw_data`).
pub fn float_tensor(p: &mut Proto, name: &str, dims: &[i64], values: &[f32]) {
    let mut raw = Vec::with_capacity(values.len() * 4);
    for v in values {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    p.packed_ints(field::TENSOR_DIMS, dims).int(field::TENSOR_DATA_TYPE, ELEM_FLOAT).string(field::TENSOR_NAME, name).bytes(field::TENSOR_RAW_DATA, &raw);
}

/// Writes an int64 `TensorProto`.
pub fn int64_tensor(p: &mut Proto, name: &str, dims: &[i64], values: &[i64]) {
    let mut raw = Vec::with_capacity(values.len() * 8);
    for v in values {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    p.packed_ints(field::TENSOR_DIMS, dims).int(field::TENSOR_DATA_TYPE, ELEM_INT64).string(field::TENSOR_NAME, name).bytes(field::TENSOR_RAW_DATA, &raw);
}

/// A `ModelProto` around an encoded `GraphProto`, with motionlake's producer fields and the given
/// metadata entries.
pub fn model(graph: &Proto, doc: &str, metadata: &[(String, String)]) -> Vec<u8> {
    let mut m = Proto::new();
    m.int(field::MODEL_IR_VERSION, IR_VERSION)
        .string(field::MODEL_PRODUCER_NAME, "motionlake")
        .string(field::MODEL_PRODUCER_VERSION, env!("CARGO_PKG_VERSION"))
        .string(field::MODEL_DOMAIN, "org.motionlake")
        .string(field::MODEL_DOC_STRING, doc)
        .bytes(field::MODEL_GRAPH, &graph.buf)
        .message(field::MODEL_OPSET_IMPORT, |o| {
            o.string(field::OPSET_DOMAIN, "").int(field::OPSET_VERSION, OPSET);
        });
    for (k, v) in metadata {
        m.message(field::MODEL_METADATA_PROPS, |e| {
            e.string(field::ENTRY_KEY, k).string(field::ENTRY_VALUE, v);
        });
    }
    m.into_bytes()
}

/// Which parts of a `GraphProto` a field belongs to (graph builders call these in any order).
pub mod graph_field {
    /// `GraphProto.node`.
    pub const NODE: u32 = super::field::GRAPH_NODE;
    /// `GraphProto.name`.
    pub const NAME: u32 = super::field::GRAPH_NAME;
    /// `GraphProto.initializer`.
    pub const INITIALIZER: u32 = super::field::GRAPH_INITIALIZER;
    /// `GraphProto.doc_string`.
    pub const DOC_STRING: u32 = super::field::GRAPH_DOC_STRING;
    /// `GraphProto.input`.
    pub const INPUT: u32 = super::field::GRAPH_INPUT;
    /// `GraphProto.output`.
    pub const OUTPUT: u32 = super::field::GRAPH_OUTPUT;
}

/// The DT-FCN's graph, without metadata.
fn dtfcn_graph(net: &DtFcn) -> Result<Proto, ModelError> {
    let arch = &net.architecture;
    arch.validate()?;
    let shapes = arch.layers();
    if net.layers.len() != shapes.len() || net.layers.iter().zip(&shapes).any(|(c, s)| c.shape != *s) {
        return Err(ModelError::new("the network's layers do not match its architecture"));
    }
    let h = arch.height as i64;
    let mut g = Proto::new();
    g.string(field::GRAPH_NAME, "dtfcn");
    let mut x = INPUT.to_string();
    if !arch.input_range.is_bytes() {
        let (scale, offset) = arch.input_range.affine();
        g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, "input_scale", &[], &[scale]));
        g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, "input_offset", &[], &[offset]));
        g.message(field::GRAPH_NODE, |n| node(n, "image_scaled", "Mul", &[INPUT, "input_scale"], &["image_scaled"], &[]));
        g.message(field::GRAPH_NODE, |n| node(n, "image_shifted", "Add", &["image_scaled", "input_offset"], &["image_shifted"], &[]));
        x = "image_shifted".to_string();
    }
    let hidden = net.layers.len() - 1;
    for (l, conv) in net.layers.iter().enumerate() {
        let s = conv.shape;
        let (wname, bname) = (format!("conv{l}.weight"), format!("conv{l}.bias"));
        // Layer 0 reads the image's planes as 3 channels of H rows with a full-height kernel; the
        // later ones are 1-row 2-D convs (ONNX Runtime's fast paths are 2-D).
        let (cin, kh) = if l == 0 { (3, h) } else { (s.inputs as i64, 1) };
        let dims = [s.outputs as i64, cin, kh, s.width as i64];
        g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, &wname, &dims, &conv.weight_oiw()));
        g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, &bname, &[s.outputs as i64], &conv.bias));
        // The classifier's bias is added after NormReLU's division (below).
        let (inputs, out): (Vec<&str>, String) = if l < hidden { (vec![&x, &wname, &bname], format!("conv{l}")) } else { (vec![&x, &wname], "logits_raw".to_string()) };
        let p = s.padding() as i64;
        g.message(field::GRAPH_NODE, |n| {
            node(
                n,
                &out,
                "Conv",
                &inputs,
                &[&out],
                &[
                    Attr::Ints("kernel_shape", &[kh, s.width as i64]),
                    Attr::Ints("pads", &[0, p, 0, p]),
                    Attr::Ints("dilations", &[1, s.dilation as i64]),
                    Attr::Ints("strides", &[1, 1]),
                    Attr::Int("group", 1),
                ],
            )
        });
        if l < hidden {
            let relu = format!("relu{l}");
            g.message(field::GRAPH_NODE, |n| node(n, &relu, "Relu", &[&out], &[&relu], &[]));
            x = relu;
        }
    }
    // NormReLU, n = h / (m + ε), folded through the linear 1 × 1 classifier:
    // W·n + b = (W·h) / (m + ε) + b. Dividing C logits instead of 512 activations saves a pass
    // over the widest tensor and lets ONNX Runtime keep its blocked layout into the classifier.
    // m = the take's max = max over frames of frame_max, unless norm_max (≥ 0) gives it.
    let last = x;
    g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, NORM_MAX, &[1], &[-1.0]));
    g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, "zero", &[], &[0.0]));
    g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, "norm_epsilon", &[], &[NORM_EPSILON as f32]));
    g.message(field::GRAPH_INITIALIZER, |t| int64_tensor(t, "squeeze_axes", &[1], &[2]));
    let bias = format!("conv{hidden}.bias");
    let steps: [(&str, &str, Vec<&str>, Vec<Attr<'_>>); 9] = [
        (FRAME_MAX, "ReduceMax", vec![&last], vec![Attr::Ints("axes", &[1, 2]), Attr::Int("keepdims", 0)]),
        ("take_max", "ReduceMax", vec![FRAME_MAX], vec![Attr::Ints("axes", &[1]), Attr::Int("keepdims", 0)]),
        ("norm_max_given", "GreaterOrEqual", vec![NORM_MAX, "zero"], vec![]),
        ("norm_scale_max", "Where", vec!["norm_max_given", NORM_MAX, "take_max"], vec![]),
        ("norm_denominator", "Add", vec!["norm_scale_max", "norm_epsilon"], vec![]),
        // [1, C, 1, T] → [1, T, 1, C] → [1, T, C]: frame-major, softmax over the contiguous axis.
        ("frame_major", "Transpose", vec!["logits_raw"], vec![Attr::Ints("perm", &[0, 3, 2, 1])]),
        ("frame_logits", "Squeeze", vec!["frame_major", "squeeze_axes"], vec![]),
        ("normalized_logits", "Div", vec!["frame_logits", "norm_denominator"], vec![]),
        ("logits", "Add", vec!["normalized_logits", &bias], vec![]),
    ];
    for (name, op, inputs, attrs) in &steps {
        g.message(field::GRAPH_NODE, |n| node(n, name, op, inputs, &[*name], attrs));
    }
    g.message(field::GRAPH_NODE, |n| node(n, PROBABILITIES, "Softmax", &["logits"], &[PROBABILITIES], &[Attr::Int("axis", 2)]));
    g.string(field::GRAPH_DOC_STRING, "DT-FCN (thesis ch. 7.4): dilated temporal convolutions, NormReLU, per-frame softmax");
    let frames = Dim::Param(FRAMES_DIM);
    g.message(field::GRAPH_INPUT, |v| value_info(v, INPUT, ELEM_FLOAT, &[Dim::Value(1), Dim::Value(3), Dim::Value(h), frames]));
    g.message(field::GRAPH_INPUT, |v| value_info(v, NORM_MAX, ELEM_FLOAT, &[Dim::Value(1)]));
    g.message(field::GRAPH_OUTPUT, |v| value_info(v, PROBABILITIES, ELEM_FLOAT, &[Dim::Value(1), frames, Dim::Value(arch.classes as i64)]));
    g.message(field::GRAPH_OUTPUT, |v| value_info(v, FRAME_MAX, ELEM_FLOAT, &[Dim::Value(1), frames]));
    Ok(g)
}

/// The network as an ONNX model carrying arbitrary metadata entries: the building block of
/// [`export`], public so that tests can write models with a broken or missing card.
pub fn export_with_metadata(net: &Model, metadata: &[(String, String)]) -> Result<Vec<u8>, ModelError> {
    let g = match net {
        Model::DtFcn(n) => dtfcn_graph(n)?,
        Model::Graph(n) => graph_net_graph(n)?,
    };
    let kind = net.architecture().kind.display_name();
    Ok(model(&g, &format!("motionlake {kind} motion segmentation model; the card is in metadata key motionlake.card"), metadata))
}

/// A graph network's graph (module [`super::graph`]): `[1, C, frames]` tensors throughout, one
/// ONNX node (or a few) per operation, then `probabilities` `[1, frames, C]`. No `norm_max` or
/// `frame_max`: only DT-FCN normalizes by the whole take.
fn graph_net_graph(net: &GraphNet<f32>) -> Result<Proto, ModelError> {
    let arch = &net.architecture;
    let plan = &net.plan;
    if net.convs.len() != plan.convs.len() || net.convs.iter().zip(&plan.convs).any(|(c, s)| c.shape != *s) || net.lstms.len() != plan.lstms.len() {
        return Err(ModelError::new("the network's parameters do not match its plan"));
    }
    let h = arch.height as i64;
    let c_in = arch.input_channels() as i64;
    let mut g = Proto::new();
    g.string(field::GRAPH_NAME, arch.kind.id());
    let name = |i: usize| format!("op{i}");
    let init = |g: &mut Proto, n: &str, dims: &[i64], v: &[f32]| {
        g.message(field::GRAPH_INITIALIZER, |t| float_tensor(t, n, dims, v));
    };
    g.message(field::GRAPH_INITIALIZER, |t| int64_tensor(t, "image_shape", &[3], &[1, c_in, -1]));
    g.message(field::GRAPH_INITIALIZER, |t| int64_tensor(t, "crop_starts", &[1], &[0]));
    g.message(field::GRAPH_INITIALIZER, |t| int64_tensor(t, "crop_axes", &[1], &[2]));
    init(&mut g, "upsample_scales", &[3], &[1.0, 1.0, 2.0]);
    init(&mut g, "channel_norm_epsilon", &[], &[CHANNEL_NORM_EPSILON as f32]);
    let mut body = Proto::new();
    let emit = |body: &mut Proto, out: &str, op: &str, inputs: &[&str], attrs: &[Attr<'_>]| {
        body.message(field::GRAPH_NODE, |n| node(n, out, op, inputs, &[out], attrs));
    };
    for (i, op) in plan.ops.iter().enumerate() {
        let out = name(i);
        match op {
            Op::Input => {
                emit(&mut body, "image_columns", "Reshape", &[INPUT, "image_shape"], &[]);
                let (scale, offset) = arch.input_range.affine();
                if arch.input_range.is_bytes() {
                    emit(&mut body, &out, "Identity", &["image_columns"], &[]);
                } else {
                    init(&mut g, "input_scale", &[], &[scale]);
                    init(&mut g, "input_offset", &[], &[offset]);
                    emit(&mut body, "image_scaled", "Mul", &["image_columns", "input_scale"], &[]);
                    emit(&mut body, &out, "Add", &["image_scaled", "input_offset"], &[]);
                }
            }
            Op::Conv { x, conv } => {
                let c = &net.convs[*conv];
                let s = c.shape;
                let (wn, bn) = (format!("conv{conv}.weight"), format!("conv{conv}.bias"));
                init(&mut g, &wn, &[s.outputs as i64, s.inputs as i64, s.width as i64], &c.weight_oiw());
                init(&mut g, &bn, &[s.outputs as i64], &c.bias);
                let (before, after) = s.pads();
                let [k, p0, p1, d] = [s.width as i64, before as i64, after as i64, s.dilation as i64];
                emit(
                    &mut body,
                    &out,
                    "Conv",
                    &[&name(*x), &wn, &bn],
                    &[Attr::Ints("kernel_shape", &[k]), Attr::Ints("pads", &[p0, p1]), Attr::Ints("dilations", &[d]), Attr::Ints("strides", &[1]), Attr::Int("group", 1)],
                );
            }
            Op::Relu(x) => emit(&mut body, &out, "Relu", &[&name(*x)], &[]),
            Op::ChannelNorm(x) => {
                let (m, dn) = (format!("{out}_max"), format!("{out}_denominator"));
                emit(&mut body, &m, "ReduceMax", &[&name(*x)], &[Attr::Ints("axes", &[1]), Attr::Int("keepdims", 1)]);
                emit(&mut body, &dn, "Add", &[&m, "channel_norm_epsilon"], &[]);
                emit(&mut body, &out, "Div", &[&name(*x), &dn], &[]);
            }
            // Dropout is training-only.
            Op::Dropout { x, .. } => emit(&mut body, &out, "Identity", &[&name(*x)], &[]),
            Op::Sum(xs) => {
                let inputs: Vec<String> = xs.iter().map(|&x| name(x)).collect();
                let refs: Vec<&str> = inputs.iter().map(String::as_str).collect();
                emit(&mut body, &out, "Sum", &refs, &[]);
            }
            Op::MaxPool2(x) => emit(&mut body, &out, "MaxPool", &[&name(*x)], &[Attr::Ints("kernel_shape", &[2]), Attr::Ints("strides", &[2]), Attr::Int("ceil_mode", 1)]),
            Op::Upsample2(x) => emit(
                &mut body,
                &out,
                "Resize",
                &[&name(*x), "", "upsample_scales"],
                &[Attr::Str("mode", "nearest"), Attr::Str("coordinate_transformation_mode", "asymmetric"), Attr::Str("nearest_mode", "floor")],
            ),
            Op::CropToInput(x) => {
                emit(&mut body, "take_frames", "Shape", &[INPUT], &[Attr::Int("start", 3), Attr::Int("end", 4)]);
                emit(&mut body, &out, "Slice", &[&name(*x), "crop_starts", "take_frames", "crop_axes"], &[]);
            }
            Op::BiLstm { x, lstm } => {
                let l = &net.lstms[*lstm];
                let hd = l.hidden as i64;
                let (wn, rn, bn) = (format!("lstm{lstm}.W"), format!("lstm{lstm}.R"), format!("lstm{lstm}.B"));
                init(&mut g, &wn, &[2, 4 * hd, l.inputs as i64], &l.w);
                init(&mut g, &rn, &[2, 4 * hd, hd], &l.r);
                // B = [Wb, Rb] per direction; Rb stays zero (one bias per gate).
                let mut b = Vec::with_capacity(16 * l.hidden);
                for dir in 0..2 {
                    b.extend_from_slice(&l.b[dir * 4 * l.hidden..(dir + 1) * 4 * l.hidden]);
                    b.extend(std::iter::repeat_n(0.0, 4 * l.hidden));
                }
                init(&mut g, &bn, &[2, 8 * hd], &b);
                let shape = format!("{out}_shape");
                g.message(field::GRAPH_INITIALIZER, |t| int64_tensor(t, &shape, &[3], &[1, 2 * hd, -1]));
                let (seq, y, yt) = (format!("{out}_sequence"), format!("{out}_y"), format!("{out}_frames_last"));
                emit(&mut body, &seq, "Transpose", &[&name(*x)], &[Attr::Ints("perm", &[2, 0, 1])]);
                emit(&mut body, &y, "LSTM", &[&seq, &wn, &rn, &bn], &[Attr::Int("hidden_size", hd), Attr::Str("direction", "bidirectional")]);
                // Y [T, 2, 1, h] → [1, 2, h, T] → [1, 2h, T]: channel = direction·h + unit.
                emit(&mut body, &yt, "Transpose", &[&y], &[Attr::Ints("perm", &[2, 1, 3, 0])]);
                emit(&mut body, &out, "Reshape", &[&yt, &shape], &[]);
            }
        }
    }
    let logits = name(plan.ops.len() - 1);
    emit(&mut body, "frame_logits", "Transpose", &[&logits], &[Attr::Ints("perm", &[0, 2, 1])]);
    emit(&mut body, PROBABILITIES, "Softmax", &["frame_logits"], &[Attr::Int("axis", 2)]);
    // Nodes after initializers: field order does not matter to protobuf, but keeps files tidy.
    g.buf.extend_from_slice(&body.buf);
    g.string(field::GRAPH_DOC_STRING, &format!("{} (motionlake graph network); per-frame softmax", arch.kind.display_name()));
    let frames = Dim::Param(FRAMES_DIM);
    g.message(field::GRAPH_INPUT, |v| value_info(v, INPUT, ELEM_FLOAT, &[Dim::Value(1), Dim::Value(3), Dim::Value(h), frames]));
    g.message(field::GRAPH_OUTPUT, |v| value_info(v, PROBABILITIES, ELEM_FLOAT, &[Dim::Value(1), frames, Dim::Value(arch.classes as i64)]));
    Ok(g)
}

/// The card's metadata entries: one `motionlake.<field>` per card field (strings as they are,
/// other values as JSON), then `motionlake.card` with the whole card as JSON.
pub fn card_metadata(card: &ModelCard) -> Result<Vec<(String, String)>, ModelError> {
    let value = serde_json::to_value(card).map_err(|e| ModelError::new(format!("cannot serialize the model card: {e}")))?;
    let serde_json::Value::Object(fields) = &value else {
        return Err(ModelError::new("the model card does not serialize to a JSON object"));
    };
    let mut out = Vec::with_capacity(fields.len() + 1);
    for (k, v) in fields {
        let text = match v {
            serde_json::Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        out.push((format!("{METADATA_PREFIX}{k}"), text));
    }
    out.push((CARD_KEY.to_string(), value.to_string()));
    Ok(out)
}

/// Content hash of a model: BLAKE3 over every parameter (convolution weights in ONNX order, then
/// biases; LSTM `W`, `R`, biases), then the card's JSON with `model_id` blanked; the first 16 hex
/// digits.
pub fn model_id(net: &Model, card: &ModelCard) -> Result<String, ModelError> {
    let mut h = blake3::Hasher::new();
    let mut feed = |v: &[f32]| {
        for x in v {
            h.update(&x.to_le_bytes());
        }
    };
    match net {
        Model::DtFcn(n) => {
            for conv in &n.layers {
                feed(&conv.weight_oiw());
                feed(&conv.bias);
            }
        }
        Model::Graph(n) => {
            for conv in &n.convs {
                feed(&conv.weight_oiw());
                feed(&conv.bias);
            }
            for l in &n.lstms {
                for p in l.parameters() {
                    feed(p);
                }
            }
        }
    }
    let mut blank = card.clone();
    blank.model_id.clear();
    let json = serde_json::to_vec(&blank).map_err(|e| ModelError::new(format!("cannot serialize the model card: {e}")))?;
    h.update(&json);
    Ok(h.finalize().to_hex()[..16].to_string())
}

/// Exports a network and its card as ONNX bytes (write them to a `.onnx` file).
///
/// The card must validate and describe this network's architecture. An empty `model_id` is filled
/// in with [`model_id`].
pub fn export(net: &Model, card: &ModelCard) -> Result<Vec<u8>, ModelError> {
    card.validate()?;
    if card.architecture != *net.architecture() {
        return Err(ModelError::new(format!(
            "the card describes {:?} but the network is {:?}",
            card.architecture,
            net.architecture()
        )));
    }
    let mut card = card.clone();
    if card.model_id.is_empty() {
        card.model_id = model_id(net, &card)?;
    }
    export_with_metadata(net, &card_metadata(&card)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_and_fields_match_the_protobuf_encoding() {
        let mut p = Proto::new();
        p.int(1, 150).int(2, -1).string(3, "hi").float(4, 1.0).packed_ints(5, &[3, 270]);
        let want: Vec<u8> = [
            vec![0x08, 0x96, 0x01],
            vec![0x10, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01],
            vec![0x1a, 0x02, b'h', b'i'],
            vec![0x25, 0x00, 0x00, 0x80, 0x3f],
            vec![0x2a, 0x03, 0x03, 0x8e, 0x02],
        ]
        .concat();
        assert_eq!(p.into_bytes(), want);
    }
}
