//! The single-threaded products of the fused training step ([`crate::train::fused_step`]), one
//! implementation per instruction set, chosen at run time.
//!
//! Two shapes cover every product of a field's forward and backward pass on a block of
//! samples held row-major (samples x features):
//! - [`Kernel::gemm_nn`]: `C = [C +] A B [+ bias] [relu]`, A (m x k) and B (k x n) row-major:
//!   a layer's forward pass (B = W^T) and its input gradient (B = W); and, with a bias per
//!   row, a layer of the inference engine on feature-major samples (A = W, B = the input).
//! - [`Kernel::gemm_tn`]: `C = [C +] A^T B [+ bias] [relu]`, A stored (k x m) and B (k x n)
//!   row-major: a weight gradient `dW += dY^T X`, reduced over the block's samples, and a
//!   layer on a feature-major input (the encoding).
//!
//! Each SIMD kernel keeps a tile of C in registers over the whole reduction and reads B's
//! rows in place, so a block of a few hundred samples never leaves the cache. Every kernel
//! sums along `k` in the same order; the SIMD ones fuse each multiply-add (one rounding) where
//! the portable one rounds twice, so results agree to rounding, not bit for bit; `tests`
//! checks each kernel this CPU has against [`Kernel::Portable`]. For one kernel, the result
//! depends only on the operands: the products are deterministic. The one bf16 kernel
//! ([`Kernel::Avx512Bf16`]) rounds both operands to bf16 and sums pairs of products; it is
//! checked against the fp32 kernels on rounded operands.
//!
//! The safe entry points check every length before an `unsafe` kernel runs, and a kernel is
//! only ever called where [`Kernel::supported`] holds for exactly the features it is compiled
//! with, so no argument reaches undefined behaviour.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod avx512bf16;
mod portable;

use serde::{Deserialize, Serialize};

/// An instruction set the products can run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// AVX512-BF16: bf16 operands (rounded in the kernel) and fp32 sums, 12 x 32 tiles of
    /// `vdpbf16ps`; the products of [`crate::train::fused_step::Precision::Bf16`] where the CPU has it,
    /// never an fp32 kernel.
    Avx512Bf16,
    /// AVX-512F: 12 x 32 tiles of C in 24 zmm registers (24 x 16 tiles for products at most
    /// 16 columns wide, and the AVX2 kernel's 12 x 8 tiles, hence AVX2 and FMA, at most 8).
    Avx512,
    /// AVX2 + FMA: 6 x 16 tiles of C in 12 ymm registers.
    Avx2,
    /// Plain Rust, for any CPU.
    Portable,
}

/// What a [`Kernel::gemm_nn`] does with C before and after the sums.
#[derive(Clone, Copy, Debug)]
pub struct Epilogue<'a> {
    /// Add the sums to C's values instead of overwriting them.
    pub accumulate: bool,
    /// Added to every row of C (one value per column): a layer on samples held row-major.
    pub bias: Option<&'a [f32]>,
    /// Added to every column of C (one value per row), after `bias`: a layer on samples held
    /// feature-major (rows of C are output features, as in the inference engine).
    pub row_bias: Option<&'a [f32]>,
    /// max(0, .) after the biases.
    pub relu: bool,
}

impl Epilogue<'_> {
    /// Overwrite C with the sums.
    pub const STORE: Epilogue<'static> = Epilogue {
        accumulate: false,
        bias: None,
        row_bias: None,
        relu: false,
    };
    /// Add the sums to C.
    pub const ACCUMULATE: Epilogue<'static> = Epilogue {
        accumulate: true,
        bias: None,
        row_bias: None,
        relu: false,
    };
}

/// `CFP_KERNEL` names a kernel that cannot be used here.
#[derive(Debug, thiserror::Error)]
#[error("CFP_KERNEL={asked}: {why}; this CPU runs {runs}")]
pub struct KernelChoiceError {
    pub asked: String,
    pub why: &'static str,
    /// The kernels this CPU runs, comma-separated.
    pub runs: String,
}

impl Kernel {
    /// Every kernel: the bf16 one, then the fp32 ones fastest first.
    pub const ALL: [Kernel; 4] = [Kernel::Avx512Bf16, Kernel::Avx512, Kernel::Avx2, Kernel::Portable];

    /// The name used on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Avx512Bf16 => "avx512bf16",
            Self::Avx512 => "avx512",
            Self::Avx2 => "avx2",
            Self::Portable => "portable",
        }
    }

    /// Parses a name of [`Kernel::name`].
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Whether this CPU has every feature the kernel is compiled with.
    pub fn supported(self) -> bool {
        match self {
            Self::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx512Bf16 => {
                // Rust's `avx512bf16` implies `avx512bw`: the compiled code may use it.
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512bf16")
            }
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// True for a kernel that rounds its operands to bf16 (and sums in fp32).
    pub fn rounds_to_bf16(self) -> bool {
        self == Self::Avx512Bf16
    }

    /// The fp32 kernels this CPU can run, fastest first.
    pub fn available() -> Vec<Kernel> {
        Self::ALL
            .into_iter()
            .filter(|k| !k.rounds_to_bf16() && k.supported())
            .collect()
    }

    /// The bf16 kernels this CPU can run (none, or [`Kernel::Avx512Bf16`]).
    pub fn available_bf16() -> Vec<Kernel> {
        Self::ALL
            .into_iter()
            .filter(|k| k.rounds_to_bf16() && k.supported())
            .collect()
    }

    /// The kernel `CFP_KERNEL` names, checked: `None` when it is unset (or empty).
    ///
    /// # Errors
    /// It names no kernel, or one this CPU cannot run; the error lists the ones it can.
    /// Binaries call this at start, so [`Kernel::detect`]'s fallback never hides a typo.
    pub fn check_env() -> Result<Option<Kernel>, KernelChoiceError> {
        let Ok(asked) = std::env::var("CFP_KERNEL") else {
            return Ok(None);
        };
        if asked.is_empty() {
            return Ok(None);
        }
        match Kernel::parse(&asked) {
            Some(k) if k.supported() => Ok(Some(k)),
            known => {
                let runs: Vec<&str> = Self::ALL
                    .into_iter()
                    .filter(|k| k.supported())
                    .map(Kernel::name)
                    .collect();
                Err(KernelChoiceError {
                    asked,
                    why: if known.is_some() {
                        "this CPU lacks its features"
                    } else {
                        "no such kernel"
                    },
                    runs: runs.join(", "),
                })
            }
        }
    }

    /// The kernel `CFP_KERNEL` names, if this CPU has it.
    fn asked() -> Option<Kernel> {
        std::env::var("CFP_KERNEL")
            .ok()
            .and_then(|v| Kernel::parse(&v))
            .filter(|k| k.supported())
    }

    /// The fastest fp32 kernel this CPU has, unless `CFP_KERNEL` names another fp32 one it has.
    pub fn detect() -> Kernel {
        static PICK: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *PICK.get_or_init(|| match Self::asked() {
            Some(k) if !k.rounds_to_bf16() => k,
            _ => Self::available()[0],
        })
    }

    /// The kernel for products with bf16 operands: the CPU's bf16 kernel, unless `CFP_KERNEL`
    /// names an fp32 one it has, or the CPU has none; then an fp32 kernel ([`Kernel::detect`]),
    /// on operands the caller rounds.
    pub fn detect_bf16() -> Kernel {
        static PICK: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *PICK.get_or_init(|| match (Self::asked(), Self::available_bf16().first()) {
            (Some(k), _) if !k.rounds_to_bf16() => k,
            (_, Some(&k)) => k,
            _ => Self::detect(),
        })
    }

    /// C (m x n, row stride `ldc`) = [C +] A (m x k, `lda`) B (k x n, `ldb`), then the
    /// epilogue's biases and ReLU.
    ///
    /// # Panics
    /// If a slice is too short for its shape and stride, a stride is below its row's length,
    /// the bias does not have `n` values or the row bias `m`, or the kernel is not
    /// [`Kernel::supported`].
    #[allow(clippy::too_many_arguments)]
    pub fn gemm_nn(
        self,
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        lda: usize,
        b: &[f32],
        ldb: usize,
        c: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        let a_layout = Layout::nn(m, k, lda);
        self.product(m, n, k, a, a_layout, b, ldb, c, ldc, epi);
    }

    /// C (m x n, `ldc`) = \[C +\] A^T B \[+ bias\] \[relu\], with A stored (k x m, row stride
    /// `lda`) and B (k x n, `ldb`).
    ///
    /// # Panics
    /// As [`Kernel::gemm_nn`].
    #[allow(clippy::too_many_arguments)]
    pub fn gemm_tn(
        self,
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        lda: usize,
        b: &[f32],
        ldb: usize,
        c: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        let a_layout = Layout::tn(m, k, lda);
        self.product(m, n, k, a, a_layout, b, ldb, c, ldc, epi);
    }

    /// B (k x n, row stride `ldb`) packed once for many products on this kernel
    /// ([`Kernel::gemm_nn_packed`], [`Kernel::gemm_tn_packed`]): a step's weights, which each
    /// block's products would otherwise pack again. `None` on the kernels that read B in place
    /// (every fp32 one): they gain nothing from it.
    ///
    /// # Panics
    /// If B does not fit its shape and stride, or the kernel is not [`Kernel::supported`].
    pub fn pack_b(self, k: usize, n: usize, b: &[f32], ldb: usize) -> Option<PackedB> {
        if self != Self::Avx512Bf16 {
            return None;
        }
        assert!(self.supported(), "kernel {} is not supported by this CPU", self.name());
        check_matrix("B", b.len(), k, n, ldb);
        if k == 0 || n == 0 {
            return Some(PackedB {
                kernel: self,
                k,
                n,
                panels: Vec::new(),
            });
        }
        let args = Args {
            m: 0,
            n,
            k,
            a: std::ptr::null(),
            a_rs: 0,
            a_cs: 0,
            b: b.as_ptr(),
            ldb,
            c: std::ptr::null_mut(),
            ldc: 0,
            b_panels: std::ptr::null(),
            accumulate: false,
            bias: std::ptr::null(),
            row_bias: std::ptr::null(),
            relu: false,
        };
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: B's k rows of n columns at stride ldb lie in `b` (checked above), the
            // only operand `pack_panels` reads; the CPU has the kernel's features (asserted).
            let panels = unsafe { avx512bf16::pack_panels(&args) };
            Some(PackedB {
                kernel: self,
                k,
                n,
                panels,
            })
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = args;
            unreachable!("no bf16 kernel off x86-64")
        }
    }

    /// [`Kernel::gemm_nn`] with B prepacked by [`Kernel::pack_b`] on this kernel: the same
    /// values as with B itself.
    ///
    /// # Panics
    /// As [`Kernel::gemm_nn`], or if `b` was packed by another kernel or is not (k x n).
    #[allow(clippy::too_many_arguments)]
    pub fn gemm_nn_packed(
        self,
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        lda: usize,
        b: &PackedB,
        c: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        let a_layout = Layout::nn(m, k, lda);
        self.product_packed(m, n, k, a, a_layout, b, c, ldc, epi);
    }

    /// [`Kernel::gemm_tn`] with B prepacked, as [`Kernel::gemm_nn_packed`].
    ///
    /// # Panics
    /// As [`Kernel::gemm_nn_packed`].
    #[allow(clippy::too_many_arguments)]
    pub fn gemm_tn_packed(
        self,
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        lda: usize,
        b: &PackedB,
        c: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        let a_layout = Layout::tn(m, k, lda);
        self.product_packed(m, n, k, a, a_layout, b, c, ldc, epi);
    }

    /// [`Kernel::product`] on a prepacked B.
    #[allow(clippy::too_many_arguments)]
    fn product_packed(
        self,
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        a_layout: Layout,
        b: &PackedB,
        c: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        assert!(
            b.kernel == self && (b.k, b.n) == (k, n),
            "kernel: B packed as {} x {} by {}, used as {k} x {n} by {}",
            b.k,
            b.n,
            b.kernel.name(),
            self.name()
        );
        let Some(args) = checked_args(m, n, k, a, a_layout, c, ldc, epi) else {
            return;
        };
        // Its panels: n.div_ceil(32) of k.div_ceil(2) x 32 pairs (built so by `pack_b`).
        self.run(&Args {
            b_panels: b.panels.as_ptr(),
            ldb: n,
            ..args
        });
    }

    /// Checks every operand, then runs the product on this kernel.
    #[allow(clippy::too_many_arguments)]
    fn product(
        self,
        m: usize,
        n: usize,
        k: usize,
        a: &[f32],
        a_layout: Layout,
        b: &[f32],
        ldb: usize,
        c: &mut [f32],
        ldc: usize,
        epi: Epilogue,
    ) {
        let Some(args) = checked_args(m, n, k, a, a_layout, c, ldc, epi) else {
            return;
        };
        check_matrix("B", b.len(), k, n, ldb);
        self.run(&Args {
            b: b.as_ptr(),
            ldb,
            ..args
        });
    }

    fn run(self, args: &Args) {
        assert!(self.supported(), "kernel {} is not supported by this CPU", self.name());
        match self {
            Self::Portable => portable::gemm(args),
            // SAFETY: `args` was checked by the calling entry point (every element it
            // addresses lies in its slice), and the CPU has the kernel's features (asserted
            // above, the same set its `target_feature` enables).
            #[cfg(target_arch = "x86_64")]
            Self::Avx512Bf16 => unsafe { avx512bf16::gemm(args) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Self::Avx512 => unsafe { avx512::gemm(args) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => unsafe { avx2::gemm(args) },
            #[cfg(not(target_arch = "x86_64"))]
            _ => unreachable!("checked by supported()"),
        }
    }
}

/// A B operand packed once for many products ([`Kernel::pack_b`]): the bf16 kernel's pairs
/// along k, 32 columns a panel. Its parts are private: a `PackedB` always holds the panels of
/// its k and n, which the kernel reads without checks.
#[derive(Clone, Debug)]
pub struct PackedB {
    kernel: Kernel,
    k: usize,
    n: usize,
    panels: Vec<u32>,
}

/// How A is stored: (rows x cols, row stride `ld`) in memory, and the strides of A's
/// element (i, p) in the product: `a[i * strides.0 + p * strides.1]`.
#[derive(Clone, Copy)]
struct Layout {
    rows: usize,
    cols: usize,
    ld: usize,
    strides: (usize, usize),
}

/// The `Args` of a product with C, A and the biases checked, B not yet given (null: the caller
/// checks and sets it, or its prepacked panels); `None` when C is empty (nothing to do).
#[allow(clippy::too_many_arguments)]
fn checked_args(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    a_layout: Layout,
    c: &mut [f32],
    ldc: usize,
    epi: Epilogue,
) -> Option<Args> {
    if m == 0 || n == 0 {
        return None;
    }
    check_matrix("C", c.len(), m, n, ldc);
    check_matrix("A", a.len(), a_layout.rows, a_layout.cols, a_layout.ld);
    if let Some(bias) = epi.bias {
        assert_eq!(bias.len(), n, "kernel: one bias per column of C");
    }
    if let Some(bias) = epi.row_bias {
        assert_eq!(bias.len(), m, "kernel: one row bias per row of C");
    }
    Some(Args {
        m,
        n,
        k,
        a: a.as_ptr(),
        a_rs: a_layout.strides.0,
        a_cs: a_layout.strides.1,
        b: std::ptr::null(),
        ldb: n,
        c: c.as_mut_ptr(),
        ldc,
        b_panels: std::ptr::null(),
        accumulate: epi.accumulate,
        bias: epi.bias.map_or(std::ptr::null(), |b| b.as_ptr()),
        row_bias: epi.row_bias.map_or(std::ptr::null(), |b| b.as_ptr()),
        relu: epi.relu,
    })
}

impl Layout {
    /// A stored (m x k, row stride `lda`), as `gemm_nn` reads it.
    fn nn(m: usize, k: usize, lda: usize) -> Self {
        Self {
            rows: m,
            cols: k,
            ld: lda,
            strides: (lda, 1),
        }
    }

    /// A stored transposed (k x m, row stride `lda`), as `gemm_tn` reads it.
    fn tn(m: usize, k: usize, lda: usize) -> Self {
        Self {
            rows: k,
            cols: m,
            ld: lda,
            strides: (1, lda),
        }
    }
}

/// Panics unless a (rows x cols) matrix with row stride `ld` fits in `len` values.
fn check_matrix(what: &str, len: usize, rows: usize, cols: usize, ld: usize) {
    if rows == 0 || cols == 0 {
        return;
    }
    assert!(
        ld >= cols,
        "kernel: {what}'s row stride {ld} is below its {cols} columns"
    );
    assert!(
        (rows - 1)
            .checked_mul(ld)
            .and_then(|x| x.checked_add(cols))
            .is_some_and(|need| need <= len),
        "kernel: {what} ({rows} x {cols}, stride {ld}) does not fit in {len} values"
    );
}

/// A checked product `C (m x n) [+]= A (m x k) B (k x n)`: A's element (i, p) at
/// `a[i * a_rs + p * a_cs]`, B's (p, j) at `b[p * ldb + j]`, C's (i, j) at `c[i * ldc + j]`.
/// Built only by the entry points above, after their checks.
#[derive(Clone, Copy)]
struct Args {
    m: usize,
    n: usize,
    k: usize,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    /// B prepacked ([`PackedB`]: the bf16 kernel's panels of this k and n), or null: then B is
    /// read from `b`.
    b_panels: *const u32,
    accumulate: bool,
    /// n values, or null.
    bias: *const f32,
    /// m values, or null.
    row_bias: *const f32,
    relu: bool,
}

#[cfg(test)]
mod tests;
