//! Parameter layouts: where each named tensor of a network lives in its flat parameter vector.

use super::{Linear, Real};
use crate::sim::rng::Rng;

/// How a tensor is initialised.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// Xavier (Glorot) uniform, gain 1: U(-b, b) with b = sqrt(6 / (fan_in + fan_out)).
    XavierUniform {
        fan_in: usize,
        fan_out: usize,
    },
    /// PyTorch's default `nn.Linear` init for weights and biases alike:
    /// U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (kaiming-uniform with a = sqrt(5) for the weights).
    TorchDefault {
        fan_in: usize,
    },
    Zeros,
}

/// One named tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamInfo {
    /// PyTorch `state_dict` name, for example `mp.l1.weight`.
    pub name: String,
    /// PyTorch shape (`weight` is out x in).
    pub shape: Vec<usize>,
    /// First element in the flat vector.
    pub offset: usize,
    pub init: Init,
}

impl ParamInfo {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.len()
    }
}

/// The tensors of one network, in registration order, packed end to end.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Layout {
    pub params: Vec<ParamInfo>,
    len: usize,
}

impl Layout {
    pub fn new() -> Layout {
        Layout::default()
    }

    /// Total number of scalars (the network's parameter count).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Register a tensor; returns its offset.
    pub fn add(&mut self, name: &str, shape: &[usize], init: Init) -> usize {
        assert!(self.find(name).is_none(), "duplicate parameter {name}");
        let offset = self.len;
        let info = ParamInfo {
            name: name.to_string(),
            shape: shape.to_vec(),
            offset,
            init,
        };
        self.len += info.len();
        self.params.push(info);
        offset
    }

    /// Register `name.weight` (out x in) and `name.bias` (out) of a Linear layer: Xavier-uniform
    /// weights and zero biases (the peer's `xavier` init), or PyTorch's default for both.
    pub fn linear(&mut self, name: &str, inp: usize, out: usize, torch_default: bool) -> Linear {
        let (wi, bi) = if torch_default {
            (
                Init::TorchDefault { fan_in: inp },
                Init::TorchDefault { fan_in: inp },
            )
        } else {
            (
                Init::XavierUniform {
                    fan_in: inp,
                    fan_out: out,
                },
                Init::Zeros,
            )
        };
        let w = self.add(&format!("{name}.weight"), &[out, inp], wi);
        let b = self.add(&format!("{name}.bias"), &[out], bi);
        Linear { inp, out, w, b }
    }

    pub fn find(&self, name: &str) -> Option<&ParamInfo> {
        self.params.iter().find(|p| p.name == name)
    }

    /// A fresh parameter vector drawn from `rng`, tensor by tensor in registration order.
    pub fn init<T: Real>(&self, rng: &mut Rng) -> Vec<T> {
        let mut p = vec![T::ZERO; self.len];
        for info in &self.params {
            let bound = match info.init {
                Init::XavierUniform { fan_in, fan_out } => (6.0 / (fan_in + fan_out) as f64).sqrt(),
                Init::TorchDefault { fan_in } => 1.0 / (fan_in as f64).sqrt(),
                Init::Zeros => 0.0,
            };
            for x in &mut p[info.range()] {
                *x = T::from_f64(if bound == 0.0 {
                    0.0
                } else {
                    rng.range_f32(-bound as f32, bound as f32) as f64
                });
            }
        }
        p
    }

    /// Copy the tensor `name` (row-major, PyTorch shape) into `params`.
    pub fn set<T: Real>(&self, params: &mut [T], name: &str, values: &[T]) -> Result<(), String> {
        let info = self
            .find(name)
            .ok_or_else(|| format!("unknown parameter {name}"))?;
        if values.len() != info.len() {
            return Err(format!(
                "{name}: {} values for shape {:?}",
                values.len(),
                info.shape
            ));
        }
        params[info.range()].copy_from_slice(values);
        Ok(())
    }

    /// The tensor `name` of `params`.
    pub fn get<'a, T: Real>(&self, params: &'a [T], name: &str) -> &'a [T] {
        let info = self
            .find(name)
            .unwrap_or_else(|| panic!("unknown parameter {name}"));
        &params[info.range()]
    }
}
