//! The AVX-512 register-tiled GEMM micro-kernel and its packing (see the parent module).

use super::*;
use std::arch::x86_64::*;

/// Rows of C per micro-tile.
const MR: usize = 8;
/// Columns of C per micro-tile (two 16-lane registers).
const NR: usize = 32;
/// Rows of B packed at a time.
const KC: usize = 256;

/// B[k0..k0+kc, :] packed as ceil(n/NR) panels of (kc x NR), zero-padded.
fn pack_b(b: &[f32], b_s: (usize, usize), k0: usize, kc: usize, n: usize, out: &mut Vec<f32>) {
    let panels = n.div_ceil(NR);
    out.clear();
    out.resize(panels * kc * NR, 0.0);
    for jp in 0..panels {
        let dst = &mut out[jp * kc * NR..(jp + 1) * kc * NR];
        let cols = NR.min(n - jp * NR);
        for p in 0..kc {
            let row = &mut dst[p * NR..p * NR + cols];
            let base = (k0 + p) * b_s.0 + jp * NR * b_s.1;
            if b_s.1 == 1 {
                row.copy_from_slice(&b[base..base + cols]);
            } else {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = b[base + j * b_s.1];
                }
            }
        }
    }
}

/// C tile (R x cols <= MR x NR) [+]= A[R rows, kc] . packed panel.
///
/// # Safety
/// The CPU has AVX-512F; C's R rows of `cols` values from `c` (row stride `c_rs`), A's
/// R x kc elements from `a` (strides `a_s`), the panel's kc rows of NR values from `panel`
/// (row stride `pst`) lie in their buffers, and no one else
/// touches that part of C during the call.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const R: usize>(
    kc: usize,
    c: *mut f32,
    c_rs: usize,
    cols: usize,
    load_c: bool,
    a: *const f32,
    a_s: (usize, usize),
    panel: *const f32,
    pst: usize,
) {
    let m0: __mmask16 = if cols >= 16 {
        0xFFFF
    } else {
        ((1u32 << cols) - 1) as __mmask16
    };
    let m1: __mmask16 = if cols >= 32 {
        0xFFFF
    } else if cols > 16 {
        ((1u32 << (cols - 16)) - 1) as __mmask16
    } else {
        0
    };
    // SAFETY: the caller's contract bounds every unmasked access: m0 and m1 cover only C's
    // `cols` columns, so masked lanes of C are never touched. A row's second half (`+ 16`)
    // is addressed with wrapping_add: it may lie past C when its mask is empty, and then
    // the masked load and store touch no memory. The panel's rows hold NR values each.
    unsafe {
        let mut acc = [[_mm512_setzero_ps(); 2]; R];
        if load_c {
            for (r, row) in acc.iter_mut().enumerate() {
                let cp = c.add(r * c_rs);
                row[0] = _mm512_maskz_loadu_ps(m0, cp);
                row[1] = _mm512_maskz_loadu_ps(m1, cp.wrapping_add(16));
            }
        }
        for p in 0..kc {
            let b0 = _mm512_loadu_ps(panel.add(p * pst));
            let b1 = _mm512_loadu_ps(panel.add(p * pst + 16));
            let ap = a.add(p * a_s.1);
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(r * a_s.0));
                row[0] = _mm512_fmadd_ps(av, b0, row[0]);
                row[1] = _mm512_fmadd_ps(av, b1, row[1]);
            }
        }
        for (r, row) in acc.iter().enumerate() {
            let cp = c.add(r * c_rs);
            _mm512_mask_storeu_ps(cp, m0, row[0]);
            _mm512_mask_storeu_ps(cp.wrapping_add(16), m1, row[1]);
        }
    }
}

/// Serial C (m x n) [+]= A (m x k) B over all of k, packing B in chunks of KC rows.
#[allow(clippy::too_many_arguments)]
fn serial(
    m: usize,
    n: usize,
    k0: usize,
    k1: usize,
    c: &mut [f32],
    c_rs: usize,
    accumulate: bool,
    a: &[f32],
    a_s: (usize, usize),
    b: &[f32],
    b_s: (usize, usize),
    packed: &mut Vec<f32>,
) {
    // Rows of B already hold whole panels when they are contiguous and n is a multiple
    // of NR: read B in place (saves copying a whole activation per weight gradient).
    let in_place = b_s.1 == 1 && n.is_multiple_of(NR);
    let mut kk = k0;
    while kk < k1 {
        let kc = KC.min(k1 - kk);
        let load_c = accumulate || kk > k0;
        let (panels, ps): (&[f32], _) = if in_place {
            (&b[kk * b_s.0..], (b_s.0, NR))
        } else {
            pack_b(b, b_s, kk, kc, n, packed);
            (packed.as_slice(), (NR, kc * NR))
        };
        block(m, n, kc, c, c_rs, load_c, &a[kk * a_s.1..], a_s, panels, ps);
        kk += kc;
    }
}

/// C [+]= A[:, 0..kc] . B-panels (kc rows), over every tile. `ps`: (row stride within a
/// panel, offset from one panel to the next).
#[allow(clippy::too_many_arguments)]
fn block(
    m: usize,
    n: usize,
    kc: usize,
    c: &mut [f32],
    c_rs: usize,
    load_c: bool,
    a: &[f32],
    a_s: (usize, usize),
    panels_data: &[f32],
    ps: (usize, usize),
) {
    let panels = n.div_ceil(NR);
    // What the tiles below read and write through raw pointers (checked here, where the
    // unsafe call is, whatever the callers checked).
    assert!(m == 1 || c_rs >= n, "matmul: C's rows overlap");
    assert!(fits(c.len(), m, n, (c_rs, 1)), "matmul: C too short");
    assert!(fits(a.len(), m, kc, a_s), "matmul: A too short");
    // Every panel's kc rows of NR values: the last one ends NR - 1 past its first.
    assert!(
        fits(panels_data.len().saturating_sub(NR - 1), kc, panels, ps),
        "matmul: panels too short"
    );
    assert!(std::arch::is_x86_feature_detected!("avx512f"), "matmul: no AVX-512F");
    for i in (0..m).step_by(MR) {
        let rows = MR.min(m - i);
        for jp in 0..panels {
            let cols = NR.min(n - jp * NR);
            // SAFETY: tile reads rows x kc of A from a[i * a_s.0 ..], the panel's kc rows
            // of NR values from jp * ps.1, and writes rows x cols
            // of C from c[i * c_rs + jp * NR ..]: all inside their buffers (asserted above,
            // i + rows <= m, jp * NR + cols <= n), C through its `&mut`; and the CPU has
            // AVX-512F, the one feature `tile` is compiled for (asserted above).
            unsafe {
                let cp = c.as_mut_ptr().add(i * c_rs + jp * NR);
                let ap = a.as_ptr().add(i * a_s.0);
                let pp = panels_data.as_ptr().add(jp * ps.1);
                let pst = ps.0;
                match rows {
                    8 => tile::<8>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    7 => tile::<7>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    6 => tile::<6>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    5 => tile::<5>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    4 => tile::<4>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    3 => tile::<3>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    2 => tile::<2>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                    _ => tile::<1>(kc, cp, c_rs, cols, load_c, ap, a_s, pp, pst),
                }
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub fn matmul(
    m: usize,
    n: usize,
    k: usize,
    c: &mut [f32],
    c_rs: usize,
    accumulate: bool,
    a: &[f32],
    a_s: (usize, usize),
    b: &[f32],
    b_s: (usize, usize),
) {
    let threads = threads_here();
    let work = m * n * k;
    if threads == 1 || work < 1 << 18 {
        serial(m, n, 0, k, c, c_rs, accumulate, a, a_s, b, b_s, &mut Vec::new());
    } else if m >= 4 * MR * threads {
        // Tall C: split rows across threads, B packed per thread.
        let rows_per = m.div_ceil(threads).div_ceil(MR) * MR;
        // Only C's m rows: a longer slice would give chunks past row m.
        let c_len = (m - 1) * c_rs + n;
        c[..c_len]
            .par_chunks_mut(rows_per * c_rs)
            .enumerate()
            .for_each(|(t, cs)| {
                let i0 = t * rows_per;
                let rows = rows_per.min(m - i0);
                serial(
                    rows,
                    n,
                    0,
                    k,
                    cs,
                    c_rs,
                    accumulate,
                    &a[i0 * a_s.0..],
                    a_s,
                    b,
                    b_s,
                    &mut Vec::new(),
                );
            });
    } else {
        // Small C, long reduction (weight gradients): split k, sum the partials in order.
        let k_per = k.div_ceil(threads);
        let partials: Vec<Vec<f32>> = (0..threads)
            .into_par_iter()
            .map(|t| {
                let (k0, k1) = (t * k_per, ((t + 1) * k_per).min(k));
                let mut part = vec![0.0f32; m * n];
                if k0 < k1 {
                    serial(m, n, k0, k1, &mut part, n, false, a, a_s, b, b_s, &mut Vec::new());
                }
                part
            })
            .collect();
        for i in 0..m {
            let row = &mut c[i * c_rs..i * c_rs + n];
            if !accumulate {
                row.fill(0.0);
            }
            for p in &partials {
                row.iter_mut().zip(&p[i * n..(i + 1) * n]).for_each(|(x, y)| *x += y);
            }
        }
    }
}
