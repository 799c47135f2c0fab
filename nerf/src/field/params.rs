//! Named parameter tensors: the plain storage every other part (dfdx forward, Adam,
//! pruning, checkpoints) reads and writes.

use rand::Rng;

/// One parameter tensor, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// e.g. `pts.3.weight`; weights are (out, in) as in PyTorch's `nn.Linear`.
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// An ordered set of named parameters (the order is the forward pass's).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamStore {
    pub params: Vec<Param>,
}

impl ParamStore {
    /// Adds a tensor filled with U(-bound, bound), PyTorch's `nn.Linear` default
    /// (bound = 1/sqrt(fan_in)); returns its index.
    pub fn push_uniform<R: Rng>(&mut self, name: String, shape: Vec<usize>, bound: f32, rng: &mut R) -> usize {
        let n = shape.iter().product();
        let data = (0..n).map(|_| rng.gen_range(-bound..bound)).collect();
        self.params.push(Param { name, shape, data });
        self.params.len() - 1
    }

    /// Total number of scalars.
    pub fn len(&self) -> usize {
        self.params.iter().map(|p| p.data.len()).sum()
    }

    /// True when the store holds no tensor.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// The tensor called `name`.
    pub fn get(&self, name: &str) -> Option<&Param> {
        self.params.iter().find(|p| p.name == name)
    }

    /// Mutable access to the tensor called `name`.
    pub fn get_mut(&mut self, name: &str) -> Option<&mut Param> {
        self.params.iter_mut().find(|p| p.name == name)
    }

    /// Number of exactly-zero scalars among tensors whose name passes `filter`.
    pub fn count_zeros(&self, filter: impl Fn(&str) -> bool) -> usize {
        self.params
            .iter()
            .filter(|p| filter(&p.name))
            .map(|p| p.data.iter().filter(|v| **v == 0.0).count())
            .sum()
    }
}
