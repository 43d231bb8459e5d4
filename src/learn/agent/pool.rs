//! Set pooling of the graph networks: one-head self-attention summed over the set (the
//! paper's), or a plain sum (the ablation of REFERENCE section 7).

use super::heads::attention;
use crate::learn::nn::{sum_pool, AttentionPool, AttentionTape, Layout};

/// How a graph network pools a set (a node's incoming edges, or all nodes or edges).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Pooling {
    /// Self-attention over the set, then summed (the paper's).
    #[default]
    Attention,
    /// The sum over the set, no parameters (the ablation).
    Sum,
}

impl Pooling {
    pub fn name(&self) -> &'static str {
        match self {
            Pooling::Attention => "attention",
            Pooling::Sum => "sum",
        }
    }
}

impl std::str::FromStr for Pooling {
    type Err = String;
    fn from_str(s: &str) -> Result<Pooling, String> {
        match s.to_ascii_lowercase().as_str() {
            "attention" => Ok(Pooling::Attention),
            "sum" => Ok(Pooling::Sum),
            _ => Err(format!("unknown pooling {s:?} (attention, sum)")),
        }
    }
}

/// Pools `sets` sets of `len` rows of width `h` into `sets` rows of width `h`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SetPool {
    /// The attention module; `None` for sum pooling.
    att: Option<AttentionPool>,
    pub h: usize,
}

impl SetPool {
    /// Registers `{prefix}q`, `k`, `v`, `dense` for attention; nothing for a sum.
    pub fn new(layout: &mut Layout, prefix: &str, h: usize, pooling: Pooling) -> SetPool {
        let att = match pooling {
            Pooling::Attention => Some(attention(layout, prefix, h)),
            Pooling::Sum => None,
        };
        SetPool { att, h }
    }

    /// `x`: (sets * len) x h, set s in rows `s * len .. (s + 1) * len`; writes `y` (sets x h).
    pub fn forward(
        &self,
        p: &[f32],
        x: &[f32],
        sets: usize,
        len: usize,
        tape: &mut AttentionTape<f32>,
        y: &mut [f32],
    ) {
        match &self.att {
            Some(att) => att.forward(p, x, sets, len, tape, y),
            None => sum_pool(x, sets, len, self.h, y),
        }
    }

    /// Backward given `dy` (sets x h): adds parameter gradients to `grad` (attention only) and
    /// writes, or with `accumulate_dx` adds, `dx` ((sets * len) x h).
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        p: &[f32],
        grad: Option<&mut [f32]>,
        x: &[f32],
        sets: usize,
        len: usize,
        tape: &mut AttentionTape<f32>,
        dy: &[f32],
        dx: Option<&mut [f32]>,
        accumulate_dx: bool,
    ) {
        match &self.att {
            Some(att) => att.backward(p, grad, x, sets, len, tape, dy, dx, accumulate_dx),
            None => {
                let Some(dx) = dx else { return };
                let h = self.h;
                // Every element of a set receives the set's gradient.
                for s in 0..sets {
                    let d = &dy[s * h..(s + 1) * h];
                    for l in 0..len {
                        let r = s * len + l;
                        let row = &mut dx[r * h..(r + 1) * h];
                        if accumulate_dx {
                            for (o, &v) in row.iter_mut().zip(d) {
                                *o += v;
                            }
                        } else {
                            row.copy_from_slice(d);
                        }
                    }
                }
            }
        }
    }
}
