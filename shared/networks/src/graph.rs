//! `graph.json`: the op list of a converted TFLite model. The typed architectures read their
//! layer parameters from it in execution order through a [`GraphReader`], which checks that the
//! file describes the architecture the code implements.

use crate::error::{NetError, Result};
use crate::kernels::{activation::Activation, tf_same_pad, Pad2d, Window};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The whole `graph.json`.
#[derive(Debug, Deserialize)]
pub struct GraphFile {
    /// Network input `[H, W, C]`.
    pub input_shape_hwc: Vec<usize>,
    /// Input normalisation, e.g. `x = (u8 - 128) * 0.0078125`.
    pub input_normalization: String,
    /// Ops in execution order.
    pub ops: Vec<GraphOp>,
}

/// One op of `graph.json` (fields absent for ops that do not use them).
#[derive(Debug, Deserialize, Clone)]
pub struct GraphOp {
    /// Position in the op list.
    pub index: usize,
    /// TFLite op name.
    pub op: String,
    /// Input tensor ids.
    pub inputs: Vec<usize>,
    /// Output tensor id.
    pub output: usize,
    /// Output shape `[1, H, W, C]` (or `[1, H, W]`).
    pub output_shape: Vec<usize>,
    /// Weight tensor name in the safetensors file.
    pub weight: Option<String>,
    /// Bias tensor name.
    pub bias: Option<String>,
    /// Weight shape (OIHW).
    pub weight_shape: Option<Vec<usize>>,
    /// Stride.
    pub stride: Option<usize>,
    /// `SAME` or `VALID`.
    pub padding: Option<String>,
    /// Dilation.
    pub dilation: Option<usize>,
    /// Groups.
    pub groups: Option<usize>,
    /// Fused activation.
    pub activation: Option<String>,
    /// Explicit padding of a PAD op, `[[top, bottom], [left, right]]`.
    pub pads_hw: Option<[[usize; 2]; 2]>,
    /// Resize target `[H, W]`.
    pub size: Option<[usize; 2]>,
    /// Resize mode.
    pub align_corners: Option<bool>,
    /// Resize mode.
    pub half_pixel_centers: Option<bool>,
}

/// Parameters of one convolution, resolved from the graph (padding made explicit).
#[derive(Debug, Clone)]
pub struct ConvSpec {
    /// Index of the conv op.
    pub index: usize,
    /// Weight tensor name.
    pub weight: String,
    /// Bias tensor name.
    pub bias: String,
    /// `[Cout, Cin/groups, kh, kw]`.
    pub weight_shape: [usize; 4],
    /// Groups (1 = dense, C = depthwise).
    pub groups: usize,
    /// Window geometry including padding.
    pub win: Window,
    /// Fused activation.
    pub act: Activation,
    /// Output tensor id.
    pub output: usize,
    /// Output `[H, W, C]`.
    pub out_hwc: [usize; 3],
}

/// Input normalisation `x = (u8 − offset) · scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalization {
    /// Subtracted from the u8 value.
    pub offset: f32,
    /// Multiplied after subtraction.
    pub scale: f32,
}

/// Walks the op list in order, resolving tensor ids, shapes and padding.
pub struct GraphReader {
    path: PathBuf,
    ops: Vec<GraphOp>,
    pos: usize,
    shapes: HashMap<usize, [usize; 3]>,
    alias: HashMap<usize, usize>,
    /// Tensor id of the network input.
    pub input_id: usize,
    /// Input `[H, W, C]`.
    pub input_hwc: [usize; 3],
    /// Input normalisation.
    pub norm: Normalization,
}

impl GraphReader {
    /// Reads and parses `graph.json`.
    pub fn open(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| NetError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let g: GraphFile = serde_json::from_str(&text).map_err(|e| NetError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let bad = |m: &str| NetError::Format {
            path: path.to_path_buf(),
            message: m.to_string(),
        };
        let hwc: [usize; 3] = g
            .input_shape_hwc
            .clone()
            .try_into()
            .map_err(|_| bad("input_shape_hwc must have 3 entries"))?;
        let norm = parse_norm(&g.input_normalization)
            .ok_or_else(|| bad("unparseable input_normalization"))?;
        let first = g.ops.first().ok_or_else(|| bad("no ops"))?;
        let input_id = *first
            .inputs
            .first()
            .ok_or_else(|| bad("first op has no input"))?;
        let mut shapes = HashMap::new();
        shapes.insert(input_id, hwc);
        Ok(Self {
            path: path.to_path_buf(),
            ops: g.ops,
            pos: 0,
            shapes,
            alias: HashMap::new(),
            input_id,
            input_hwc: hwc,
            norm,
        })
    }

    /// An error at the current op.
    pub fn err(&self, message: impl Into<String>) -> NetError {
        NetError::Graph {
            path: self.path.clone(),
            index: self.pos,
            message: message.into(),
        }
    }

    /// Resolves QUANTIZE aliases: the float graph's QUANTIZE ops are identities.
    pub fn resolve(&self, id: usize) -> usize {
        let mut id = id;
        while let Some(&a) = self.alias.get(&id) {
            id = a;
        }
        id
    }

    /// Shape `[H, W, C]` of a tensor produced so far.
    pub fn shape(&self, id: usize) -> Result<[usize; 3]> {
        self.shapes
            .get(&self.resolve(id))
            .copied()
            .ok_or_else(|| self.err(format!("tensor {id} used before it is produced")))
    }

    fn record(&mut self, op: &GraphOp) -> Result<[usize; 3]> {
        let s = &op.output_shape;
        let hwc = match s.len() {
            4 => [s[1], s[2], s[3]],
            3 => [s[1], s[2], 1],
            _ => return Err(self.err(format!("unexpected output shape {s:?}"))),
        };
        self.shapes.insert(op.output, hwc);
        Ok(hwc)
    }

    /// Skips identity QUANTIZE ops, returning the next real op (without consuming it).
    fn peek_real(&mut self) -> Result<GraphOp> {
        while let Some(op) = self.ops.get(self.pos) {
            if op.op != "QUANTIZE" {
                return Ok(op.clone());
            }
            let src = *op
                .inputs
                .first()
                .ok_or_else(|| self.err("QUANTIZE without input"))?;
            // Every alias must name a fresh tensor after an existing chain, so that the
            // aliases stay a forest and `resolve` ends (a mutated graph.json with a QUANTIZE
            // whose output is its own input made it loop forever; found by the parser fuzz).
            if self.resolve(src) == op.output
                || self.alias.contains_key(&op.output)
                || self.shapes.contains_key(&op.output)
            {
                return Err(self.err(format!(
                    "QUANTIZE output {} is already a tensor (an alias cycle)",
                    op.output
                )));
            }
            self.alias.insert(op.output, src);
            self.pos += 1;
        }
        Err(self.err("graph ended early"))
    }

    /// Input ids of the next real op, without consuming it.
    pub fn peek_inputs(&mut self) -> Result<Vec<usize>> {
        Ok(self.peek_real()?.inputs)
    }

    /// Type of the next real (non-QUANTIZE) op, without consuming it.
    pub fn next_kind(&mut self) -> Result<String> {
        Ok(self.peek_real()?.op)
    }

    /// Consumes the next op, which must be of type `kind`.
    pub fn expect(&mut self, kind: &str) -> Result<GraphOp> {
        let op = self.peek_real()?;
        if op.op != kind {
            return Err(self.err(format!("expected {kind}, found {}", op.op)));
        }
        self.record(&op)?;
        self.pos += 1;
        Ok(op)
    }

    /// Consumes an optional PAD followed by a CONV_2D / DEPTHWISE_CONV_2D of type `kind`,
    /// whose input must be `input` (a tensor id); padding is resolved to explicit pixels.
    pub fn conv(&mut self, kind: &str, input: usize) -> Result<ConvSpec> {
        let mut src = self.resolve(input);
        let mut pad = Pad2d::default();
        let mut in_hwc = self.shape(src)?;
        if self.peek_real()?.op == "PAD" {
            let p = self.expect("PAD")?;
            self.check_input(&p, src)?;
            let [[t, b], [l, r]] = p.pads_hw.ok_or_else(|| self.err("PAD without pads_hw"))?;
            pad = Pad2d {
                top: t,
                bottom: b,
                left: l,
                right: r,
            };
            src = p.output;
        }
        let op = self.expect(kind)?;
        self.check_input(&op, src)?;
        let field = |o: Option<usize>, n: &str| o.ok_or_else(|| self.err(format!("missing {n}")));
        let stride = field(op.stride, "stride")?;
        let dilation = field(op.dilation, "dilation")?;
        let groups = field(op.groups, "groups")?;
        let ws: [usize; 4] = op
            .weight_shape
            .clone()
            .and_then(|v| v.try_into().ok())
            .ok_or_else(|| self.err("missing weight_shape"))?;
        if let Some(why) = bad_conv_fields(stride, dilation, groups, ws, in_hwc) {
            return Err(self.err(why));
        }
        match op.padding.as_deref() {
            Some("SAME") => {
                let (t, b) = tf_same_pad(in_hwc[0], ws[2], stride, dilation);
                let (l, r) = tf_same_pad(in_hwc[1], ws[3], stride, dilation);
                pad = Pad2d {
                    top: pad.top + t,
                    bottom: pad.bottom + b,
                    left: pad.left + l,
                    right: pad.right + r,
                };
            }
            Some("VALID") => {}
            other => return Err(self.err(format!("unsupported padding {other:?}"))),
        }
        let win = Window {
            kh: ws[2],
            kw: ws[3],
            stride,
            dilation,
            pad,
        };
        let out_hwc = self.shape(op.output)?;
        if in_hwc[2] != ws[1] * groups {
            in_hwc[2] = 0;
        }
        if win.output_size(in_hwc[0], in_hwc[1]) != (out_hwc[0], out_hwc[1]) || in_hwc[2] == 0 {
            return Err(self.err("conv output shape disagrees with its input and window"));
        }
        let act_s = op.activation.clone().unwrap_or_else(|| "none".into());
        let act =
            Activation::parse(&act_s).ok_or_else(|| self.err(format!("activation {act_s}")))?;
        Ok(ConvSpec {
            index: op.index,
            weight: op
                .weight
                .clone()
                .ok_or_else(|| self.err("missing weight"))?,
            bias: op.bias.clone().ok_or_else(|| self.err("missing bias"))?,
            weight_shape: ws,
            groups,
            win,
            act,
            output: op.output,
            out_hwc,
        })
    }

    /// Checks that `op` reads tensor `src` as its first input.
    pub fn check_input(&self, op: &GraphOp, src: usize) -> Result<()> {
        match op.inputs.first() {
            Some(&i) if self.resolve(i) == self.resolve(src) => Ok(()),
            other => Err(self.err(format!("{} reads {other:?}, expected tensor {src}", op.op))),
        }
    }

    /// Checks that `op` reads exactly the tensors `srcs` (in that order).
    pub fn check_inputs(&self, op: &GraphOp, srcs: &[usize]) -> Result<()> {
        let got: Vec<usize> = op.inputs.iter().map(|&i| self.resolve(i)).collect();
        let want: Vec<usize> = srcs.iter().map(|&i| self.resolve(i)).collect();
        if got == want {
            Ok(())
        } else {
            Err(self.err(format!("{} reads {got:?}, expected {want:?}", op.op)))
        }
    }

    /// Checks that every op was consumed.
    pub fn finish(mut self) -> Result<()> {
        match self.peek_real() {
            Ok(op) => Err(self.err(format!("unexpected trailing op {}", op.op))),
            Err(_) => Ok(()),
        }
    }
}

/// Parses `x = (u8 - A) * B`.
fn parse_norm(s: &str) -> Option<Normalization> {
    let rest = s.split("(u8 - ").nth(1)?;
    let (a, rest) = rest.split_once(')')?;
    let b = rest.split('*').nth(1)?.trim();
    Some(Normalization {
        offset: a.trim().parse().ok()?,
        scale: b.parse().ok()?,
    })
}

/// Why a conv's fields cannot describe a convolution (`None` when they can): a stride,
/// dilation, group count or kernel size of 0, or an empty input, would divide by zero or
/// underflow in the window arithmetic (`tf_same_pad`, `Window::output_size`) instead of
/// giving an error that names the op.
fn bad_conv_fields(
    stride: usize,
    dilation: usize,
    groups: usize,
    weight_shape: [usize; 4],
    in_hwc: [usize; 3],
) -> Option<String> {
    let named = [
        ("stride", stride),
        ("dilation", dilation),
        ("groups", groups),
        ("kernel height", weight_shape[2]),
        ("kernel width", weight_shape[3]),
        ("input height", in_hwc[0]),
        ("input width", in_hwc[1]),
    ];
    named
        .iter()
        .find(|(_, v)| *v == 0)
        .map(|(name, _)| format!("{name} is 0"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_sized_conv_fields_are_errors_not_panics() {
        let ok = bad_conv_fields(2, 1, 1, [32, 3, 3, 3], [224, 224, 3]);
        assert_eq!(ok, None);
        assert_eq!(
            bad_conv_fields(0, 1, 1, [32, 3, 3, 3], [224, 224, 3]).as_deref(),
            Some("stride is 0")
        );
        assert_eq!(
            bad_conv_fields(1, 1, 1, [32, 3, 0, 3], [224, 224, 3]).as_deref(),
            Some("kernel height is 0")
        );
        assert_eq!(
            bad_conv_fields(1, 0, 1, [32, 3, 3, 3], [224, 224, 3]).as_deref(),
            Some("dilation is 0")
        );
        assert_eq!(
            bad_conv_fields(1, 1, 0, [32, 3, 3, 3], [224, 224, 3]).as_deref(),
            Some("groups is 0")
        );
        assert_eq!(
            bad_conv_fields(1, 1, 1, [32, 3, 3, 3], [0, 224, 3]).as_deref(),
            Some("input height is 0")
        );
    }

    #[test]
    fn parses_normalisation_strings() {
        let n = parse_norm("x = (u8 - 128) * 0.0078125").unwrap();
        assert_eq!(
            n,
            Normalization {
                offset: 128.0,
                scale: 0.0078125
            }
        );
        let n = parse_norm("x = (u8 - 0) * 0.003921568859368563").unwrap();
        assert!((n.scale - 1.0 / 255.0).abs() < 1e-9);
    }

    #[test]
    fn tf_same_padding_is_asymmetric_at_stride_two() {
        assert_eq!(tf_same_pad(513, 3, 2, 1), (1, 1));
        assert_eq!(tf_same_pad(224, 3, 2, 1), (0, 1));
        assert_eq!(tf_same_pad(33, 3, 1, 2), (2, 2));
    }

    /// A QUANTIZE whose output is already a tensor (here its own input, or an alias made
    /// before) is an error; before, `resolve` looped forever on the cycle (parser fuzz).
    #[test]
    fn a_quantize_alias_cycle_is_an_error_not_a_hang() {
        let dir = tempfile::tempdir().unwrap();
        let op = |index: usize, input: usize, output: usize| {
            format!(
                r#"{{"index":{index},"op":"QUANTIZE","inputs":[{input}],"output":{output},"output_shape":[1,4,4,3]}}"#
            )
        };
        let graph = |ops: &[String]| {
            format!(
                r#"{{"input_shape_hwc":[4,4,3],"input_normalization":"x = (u8 - 0) * 1.0","ops":[{}]}}"#,
                ops.join(",")
            )
        };
        for ops in [
            vec![op(0, 7, 7)],
            vec![op(0, 7, 1), op(1, 1, 7)],
            vec![op(0, 7, 1), op(1, 7, 1)],
        ] {
            let path = dir.path().join("graph.json");
            std::fs::write(&path, graph(&ops)).unwrap();
            let mut g = GraphReader::open(&path).unwrap();
            let err = g.next_kind().unwrap_err().to_string();
            assert!(
                err.contains("alias cycle") && err.contains("graph.json"),
                "{err}"
            );
        }
    }
}
