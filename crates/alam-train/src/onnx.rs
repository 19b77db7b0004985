//! ONNX export of our networks: a small protobuf writer for the subset of `onnx.proto` we
//! need (MatMul, Add, Sub, Div, Elu, Concat, Slice, Unsqueeze, Transpose, Conv, Flatten),
//! opset 17, float32. The graphs are deterministic (mean) policies.

use burn::nn::Linear;
use burn::tensor::Tensor;

use alam_ppo::adaptation::AdaptationModule;
use alam_ppo::modules::Mlp;
use alam_ppo::normalizer::Normalizer;

/// The opset the graphs use.
pub const OPSET: i64 = 17;

// ---- protobuf wire format ----

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, ((field as u64) << 3) | wire as u64);
}

fn int(out: &mut Vec<u8>, field: u32, v: i64) {
    key(out, field, 0);
    varint(out, v as u64);
}

fn bytes(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

fn string(out: &mut Vec<u8>, field: u32, s: &str) {
    bytes(out, field, s.as_bytes());
}

const FLOAT: i64 = 1;
const INT64: i64 = 7;

/// An attribute of a node.
enum Attr {
    Float(&'static str, f32),
    Int(&'static str, i64),
    Ints(&'static str, Vec<i64>),
}

fn attribute(a: &Attr) -> Vec<u8> {
    let mut out = Vec::new();
    match a {
        Attr::Float(name, v) => {
            string(&mut out, 1, name);
            key(&mut out, 2, 5);
            out.extend_from_slice(&v.to_le_bytes());
            int(&mut out, 20, 1);
        }
        Attr::Int(name, v) => {
            string(&mut out, 1, name);
            int(&mut out, 3, *v);
            int(&mut out, 20, 2);
        }
        Attr::Ints(name, vs) => {
            string(&mut out, 1, name);
            for v in vs {
                int(&mut out, 8, *v);
            }
            int(&mut out, 20, 7);
        }
    }
    out
}

/// A dimension of a graph input or output: fixed, or symbolic (e.g. the batch).
#[derive(Clone, Debug)]
pub enum Dim {
    /// A fixed size.
    Fixed(usize),
    /// A named free size.
    Named(&'static str),
}

fn value_info(name: &str, dims: &[Dim]) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in dims {
        let mut dim = Vec::new();
        match d {
            Dim::Fixed(n) => int(&mut dim, 1, *n as i64),
            Dim::Named(s) => string(&mut dim, 2, s),
        }
        bytes(&mut shape, 1, &dim);
    }
    let mut tensor_type = Vec::new();
    int(&mut tensor_type, 1, FLOAT);
    bytes(&mut tensor_type, 2, &shape);
    let mut type_proto = Vec::new();
    bytes(&mut type_proto, 1, &tensor_type);
    let mut out = Vec::new();
    string(&mut out, 1, name);
    bytes(&mut out, 2, &type_proto);
    out
}

/// An ONNX graph under construction.
#[derive(Default)]
pub struct Graph {
    nodes: Vec<Vec<u8>>,
    initializers: Vec<Vec<u8>>,
    inputs: Vec<Vec<u8>>,
    outputs: Vec<Vec<u8>>,
    next: usize,
}

fn floats_of<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 tensor")
}

impl Graph {
    /// A fresh value name.
    fn fresh(&mut self, stem: &str) -> String {
        self.next += 1;
        format!("{stem}_{}", self.next)
    }

    /// Declares a graph input.
    pub fn input(&mut self, name: &str, dims: &[Dim]) -> String {
        self.inputs.push(value_info(name, dims));
        name.to_string()
    }

    /// Declares `value` a graph output named `name` (through an Identity node).
    pub fn output(&mut self, value: &str, name: &str, dims: &[Dim]) {
        self.node("Identity", &[value], name, vec![]);
        self.outputs.push(value_info(name, dims));
    }

    /// A float constant.
    pub fn constant(&mut self, stem: &str, dims: &[usize], data: &[f32]) -> String {
        let name = self.fresh(stem);
        let mut t = Vec::new();
        for d in dims {
            int(&mut t, 1, *d as i64);
        }
        int(&mut t, 2, FLOAT);
        string(&mut t, 8, &name);
        let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        bytes(&mut t, 9, &raw);
        self.initializers.push(t);
        name
    }

    fn constant_i64(&mut self, stem: &str, data: &[i64]) -> String {
        let name = self.fresh(stem);
        let mut t = Vec::new();
        int(&mut t, 1, data.len() as i64);
        int(&mut t, 2, INT64);
        string(&mut t, 8, &name);
        let raw: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        bytes(&mut t, 9, &raw);
        self.initializers.push(t);
        name
    }

    fn node(&mut self, op: &str, inputs: &[&str], output: &str, attrs: Vec<Attr>) {
        let mut n = Vec::new();
        for i in inputs {
            string(&mut n, 1, i);
        }
        string(&mut n, 2, output);
        string(&mut n, 3, output);
        string(&mut n, 4, op);
        for a in &attrs {
            bytes(&mut n, 5, &attribute(a));
        }
        self.nodes.push(n);
    }

    fn op(&mut self, op: &str, inputs: &[&str], attrs: Vec<Attr>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.node(op, inputs, &out, attrs);
        out
    }

    /// (x − mean) / (σ + ε) with the normaliser's statistics (identity without one).
    pub fn normalize(&mut self, x: &str, nz: Option<&Normalizer>) -> String {
        let Some(nz) = nz else { return x.to_string() };
        let mean: Vec<f32> = nz.mean.iter().map(|&m| m as f32).collect();
        let scale: Vec<f32> = nz.var.iter().map(|&v| (v.sqrt() + nz.eps) as f32).collect();
        let m = self.constant("obs_mean", &[mean.len()], &mean);
        let s = self.constant("obs_std", &[scale.len()], &scale);
        let centred = self.op("Sub", &[x, &m], vec![]);
        self.op("Div", &[&centred, &s], vec![])
    }

    /// x·W + b of a burn linear layer (weight `[in, out]`); x may have leading batch dims.
    pub fn linear(&mut self, x: &str, layer: &Linear) -> String {
        let w = layer.weight.val();
        let [i, o] = w.dims();
        let w = self.constant("weight", &[i, o], &floats_of(w));
        let y = self.op("MatMul", &[x, &w], vec![]);
        match &layer.bias {
            Some(b) => {
                let b = self.constant("bias", &[o], &floats_of(b.val()));
                self.op("Add", &[&y, &b], vec![])
            }
            None => y,
        }
    }

    /// ELU with α = 1.
    pub fn elu(&mut self, x: &str) -> String {
        self.op("Elu", &[x], vec![Attr::Float("alpha", 1.0)])
    }

    /// An [`Mlp`]: linear layers with ELU between them.
    pub fn mlp(&mut self, x: &str, mlp: &Mlp) -> String {
        let n = mlp.layers().len();
        let mut h = x.to_string();
        for (k, layer) in mlp.layers().iter().enumerate() {
            h = self.linear(&h, layer);
            if k + 1 < n {
                h = self.elu(&h);
            }
        }
        h
    }

    /// Concatenation along `axis`.
    pub fn concat(&mut self, xs: &[&str], axis: i64) -> String {
        self.op("Concat", xs, vec![Attr::Int("axis", axis)])
    }

    /// `x[:, start.., :]` along axis 1.
    pub fn slice_axis1_from(&mut self, x: &str, start: i64) -> String {
        let starts = self.constant_i64("starts", &[start]);
        let ends = self.constant_i64("ends", &[i64::MAX]);
        let axes = self.constant_i64("axes", &[1]);
        self.op("Slice", &[x, &starts, &ends, &axes], vec![])
    }

    /// Inserts a size-1 axis at `axis`.
    pub fn unsqueeze(&mut self, x: &str, axis: i64) -> String {
        let axes = self.constant_i64("axes", &[axis]);
        self.op("Unsqueeze", &[x, &axes], vec![])
    }

    /// φ on a history `[N, H, step]` → ẑ `[N, latent]`.
    pub fn adaptation(&mut self, history: &str, module: &AdaptationModule) -> String {
        if let Some(mlp) = &module.mlp {
            let flat = self.op("Flatten", &[history], vec![Attr::Int("axis", 1)]);
            return self.mlp(&flat, mlp);
        }
        let c = module.conv.as_ref().expect("one architecture is set");
        let e = self.linear(history, &c.embed);
        let e = self.elu(&e);
        let mut x = self.op("Transpose", &[&e], vec![Attr::Ints("perm", vec![0, 2, 1])]);
        for conv in &c.convs {
            let w = conv.weight.val();
            let [co, ci, k] = w.dims();
            let stride = conv.stride as i64;
            let wn = self.constant("conv_weight", &[co, ci, k], &floats_of(w));
            let b = conv.bias.as_ref().expect("convolutions have a bias");
            let bn = self.constant("conv_bias", &[co], &floats_of(b.val()));
            let y = self.op(
                "Conv",
                &[&x, &wn, &bn],
                vec![Attr::Ints("kernel_shape", vec![k as i64]), Attr::Ints("strides", vec![stride])],
            );
            x = self.elu(&y);
        }
        let flat = self.op("Flatten", &[&x], vec![Attr::Int("axis", 1)]);
        self.linear(&flat, &c.head)
    }

    /// The serialised ModelProto.
    pub fn to_model_bytes(&self, graph_name: &str, producer: &str) -> Vec<u8> {
        let mut g = Vec::new();
        for n in &self.nodes {
            bytes(&mut g, 1, n);
        }
        string(&mut g, 2, graph_name);
        for t in &self.initializers {
            bytes(&mut g, 5, t);
        }
        for i in &self.inputs {
            bytes(&mut g, 11, i);
        }
        for o in &self.outputs {
            bytes(&mut g, 12, o);
        }
        let mut opset = Vec::new();
        string(&mut opset, 1, "");
        int(&mut opset, 2, OPSET);
        let mut m = Vec::new();
        int(&mut m, 1, 8);
        string(&mut m, 2, producer);
        bytes(&mut m, 7, &g);
        bytes(&mut m, 8, &opset);
        m
    }
}
