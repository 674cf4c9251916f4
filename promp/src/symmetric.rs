//! Symmetric matrices stored as the lower triangle of 8×8 tiles.
//!
//! Conditioning is memory-bound: its two dense steps, `Σ_ω Hᵀ` and `Σ_ω − CᵀC`, each stream the
//! whole weight covariance through the cache (93 KB for 6 dims × 18 basis functions, twice the
//! L1 data cache). Storing only the tiles on and below the diagonal halves those bytes (53 KB),
//! and with every tile 64-byte aligned a tile column is exactly one cache line, so no vector load
//! or store straddles two lines (a dense column of 108 doubles starts at every other half line)
//! and the mirrored upper half needs no transposes.
//!
//! Layout, for an n×n matrix with b = ⌈n/8⌉ tile rows: tile (I, J), I ≥ J, is tile number
//! `J·b − J(J−1)/2 + (I − J)` (block column by block column, top to bottom); inside a tile,
//! entry (i, j) is element `(j mod 8)·8 + (i mod 8)` (column-major). Diagonal tiles are stored in
//! full, their upper half the exact mirror of the lower; entries past n (the last tile row and
//! column) are +0. Every constructor keeps these invariants, so `==` compares matrices.

use nalgebra::{DMatrix, DVector};

use crate::error::PrompError;

/// Rows (and columns) per tile.
pub(crate) const TILE: usize = 8;

/// One 8×8 tile, column-major, on a cache-line boundary.
#[derive(Clone, Copy, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct Tile(pub(crate) [f64; TILE * TILE]);

impl Tile {
    const ZERO: Tile = Tile([0.0; TILE * TILE]);
}

/// A symmetric n×n matrix (the weight covariance Σ_ω), stored as its lower triangle of tiles.
/// See the module documentation for the layout.
#[derive(Clone, PartialEq)]
pub struct SymmetricMatrix {
    n: usize,
    tiles: Vec<Tile>,
}

/// Tile rows (= tile columns) of an n×n matrix.
pub(crate) const fn tile_rows(n: usize) -> usize {
    n.div_ceil(TILE)
}

/// n rounded up to whole tiles: the column length of vectors that line up with the tiles.
pub(crate) const fn padded(n: usize) -> usize {
    tile_rows(n) * TILE
}

/// Tiles stored for an n×n matrix.
pub(crate) fn tile_count(n: usize) -> usize {
    let b = tile_rows(n);
    b * (b + 1) / 2
}

/// Index of tile (I, J), I ≥ J, among the `b` tile rows' tiles.
#[inline(always)]
pub(crate) fn tile_index(ti: usize, tj: usize, b: usize) -> usize {
    tj * b - tj * tj.saturating_sub(1) / 2 + (ti - tj)
}

impl SymmetricMatrix {
    /// The n×n zero matrix.
    pub fn zeros(n: usize) -> SymmetricMatrix {
        SymmetricMatrix {
            n,
            tiles: vec![Tile::ZERO; tile_count(n)],
        }
    }

    /// The n×n matrix with entry (i, j) = (j, i) = `f(i, j)`; `f` is asked for i ≥ j only.
    pub fn from_lower_fn(n: usize, mut f: impl FnMut(usize, usize) -> f64) -> SymmetricMatrix {
        let mut m = SymmetricMatrix::zeros(n);
        for j in 0..n {
            for i in j..n {
                m.set(i, j, f(i, j));
            }
        }
        m
    }

    /// The symmetric matrix with the lower triangle of the square `m` (its upper triangle is not
    /// read).
    pub fn from_lower(m: &DMatrix<f64>) -> Result<SymmetricMatrix, PrompError> {
        if !m.is_square() {
            return Err(PrompError::Shape {
                what: "symmetric matrix",
                got: format!("{}×{}", m.nrows(), m.ncols()),
                expected: "a square matrix".into(),
            });
        }
        Ok(SymmetricMatrix::from_lower_fn(m.nrows(), |i, j| m[(i, j)]))
    }

    /// Rows (= columns).
    pub fn dim(&self) -> usize {
        self.n
    }

    /// Position of entry (i, j) in the flat storage; panics outside n×n.
    #[inline]
    fn position(&self, i: usize, j: usize) -> usize {
        assert!(
            i < self.n && j < self.n,
            "index ({i}, {j}) outside {0}×{0}",
            self.n
        );
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let t = tile_index(i / TILE, j / TILE, tile_rows(self.n));
        t * TILE * TILE + (j % TILE) * TILE + i % TILE
    }

    /// Entry (i, j) = (j, i); panics outside n×n.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.as_slice()[self.position(i, j)]
    }

    /// Sets entries (i, j) and (j, i) to `v`; panics outside n×n.
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        let p = self.position(i, j);
        let values = self.as_mut_slice();
        if i / TILE == j / TILE {
            // A diagonal tile holds both entries.
            let base = p - p % (TILE * TILE);
            values[base + (j % TILE) * TILE + i % TILE] = v;
            values[base + (i % TILE) * TILE + j % TILE] = v;
        } else {
            values[p] = v;
        }
    }

    /// The dense n×n matrix.
    pub fn to_dense(&self) -> DMatrix<f64> {
        let n = self.n;
        let mut m = DMatrix::zeros(n, n);
        let dense = m.as_mut_slice();
        for (i, j, v) in self.stored().filter(|&(i, j, _)| i < n && j < n) {
            dense[j * n + i] = v;
            dense[i * n + j] = v;
        }
        m
    }

    /// The diagonal.
    pub fn diagonal(&self) -> DVector<f64> {
        DVector::from_fn(self.n, |i, _| self.get(i, i))
    }

    /// The first entry (i ≥ j, column by column) that is NaN or infinite, as (i, j).
    pub fn first_non_finite(&self) -> Option<(usize, usize)> {
        self.stored()
            .filter(|&(i, j, v)| i >= j && i < self.n && !v.is_finite())
            .map(|(i, j, _)| (i, j))
            .min_by_key(|&(i, j)| (j, i))
    }

    /// Every stored value with its (i, j), padding and both halves of diagonal tiles included,
    /// in storage order.
    fn stored(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let b = tile_rows(self.n);
        (0..b)
            .flat_map(move |tj| (tj..b).map(move |ti| (ti, tj)))
            .zip(&self.tiles)
            .flat_map(|((ti, tj), tile)| {
                tile.0
                    .iter()
                    .enumerate()
                    .map(move |(k, &v)| (ti * TILE + k % TILE, tj * TILE + k / TILE, v))
            })
    }

    /// The matrix whose flat storage is `values` (a kernel's output), for the tests.
    #[cfg(test)]
    pub(crate) fn from_storage(n: usize, values: &[f64]) -> SymmetricMatrix {
        let mut m = SymmetricMatrix::zeros(n);
        m.as_mut_slice().copy_from_slice(values);
        m
    }

    /// Asserts the layout's invariants: every value past n is +0, and every diagonal tile is its
    /// own exact mirror.
    #[cfg(test)]
    pub(crate) fn assert_layout(&self, what: &str) {
        for (i, j, v) in self.stored() {
            if i >= self.n || j >= self.n {
                assert_eq!(v.to_bits(), 0, "{what}: padding ({i},{j})");
            } else if i / TILE == j / TILE {
                // The transposed element of the same diagonal tile.
                let t = tile_index(i / TILE, j / TILE, tile_rows(self.n));
                let mirror = self.as_slice()[t * TILE * TILE + (i % TILE) * TILE + j % TILE];
                assert_eq!(v.to_bits(), mirror.to_bits(), "{what}: ({i},{j})");
            }
        }
    }

    /// All tiles as one slice of `tile_count(n) · 64` values (64-byte aligned).
    pub(crate) fn as_slice(&self) -> &[f64] {
        // SAFETY: `Tile` is `repr(C)` around `[f64; 64]`, so `tiles` is that many contiguous f64.
        unsafe {
            std::slice::from_raw_parts(
                self.tiles.as_ptr().cast::<f64>(),
                self.tiles.len() * TILE * TILE,
            )
        }
    }

    /// [`SymmetricMatrix::as_slice`], mutable; the caller keeps the layout's invariants.
    pub(crate) fn as_mut_slice(&mut self) -> &mut [f64] {
        // SAFETY: as in `as_slice`.
        unsafe {
            std::slice::from_raw_parts_mut(
                self.tiles.as_mut_ptr().cast::<f64>(),
                self.tiles.len() * TILE * TILE,
            )
        }
    }

    /// Makes this an n×n matrix whose storage `write` fills completely: `write` gets the
    /// (uninitialised) `tile_count(n) · 64` values, reusing the allocation, and returns `Some`
    /// if it wrote them all (`None`: the matrix becomes n×n zeros). Returns what `write`
    /// returned. Skips zeroing 53 KB that is overwritten at once.
    pub(crate) fn overwrite<R>(
        &mut self,
        n: usize,
        write: impl FnOnce(&mut [std::mem::MaybeUninit<f64>]) -> Option<R>,
    ) -> Option<R> {
        let count = tile_count(n);
        self.n = n;
        self.tiles.clear();
        self.tiles.reserve(count);
        let spare = &mut self.tiles.spare_capacity_mut()[..count];
        // SAFETY: `Tile` is `repr(C)` around `[f64; 64]`; MaybeUninit<T> has T's layout.
        let values = unsafe {
            std::slice::from_raw_parts_mut(
                spare.as_mut_ptr().cast::<std::mem::MaybeUninit<f64>>(),
                count * TILE * TILE,
            )
        };
        let written = write(values);
        if written.is_some() {
            // SAFETY: `write` initialised all `count` tiles.
            unsafe { self.tiles.set_len(count) };
        } else {
            self.tiles.resize(count, Tile::ZERO);
        }
        written
    }
}

impl std::ops::Index<(usize, usize)> for SymmetricMatrix {
    type Output = f64;

    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        &self.as_slice()[self.position(i, j)]
    }
}

impl std::fmt::Debug for SymmetricMatrix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SymmetricMatrix")
            .field("n", &self.n)
            .field("dense", &self.to_dense())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense(n: usize) -> DMatrix<f64> {
        let a = DMatrix::from_fn(n, n, |i, j| ((i * 31 + j * 17) % 13) as f64 - 6.0);
        &a + a.transpose()
    }

    #[test]
    fn round_trips_every_size_and_keeps_the_layout_invariants() {
        for n in [0, 1, 7, 8, 9, 16, 17, 108] {
            let m = dense(n);
            let s = SymmetricMatrix::from_lower(&m).unwrap();
            assert_eq!(s.dim(), n);
            assert_eq!(s.to_dense(), m, "n = {n}");
            assert_eq!(s.as_slice().len(), tile_count(n) * 64);
            assert_eq!(s.as_slice().as_ptr() as usize % 64, 0);
            s.assert_layout(&format!("n = {n}"));
            for (i, j, v) in s.stored().filter(|&(i, j, _)| i < n && j < n) {
                assert_eq!(v, m[(i, j)], "({i},{j}), n = {n}");
            }
        }
    }

    #[test]
    fn set_writes_both_halves_and_reads_only_the_lower_triangle() {
        let mut upper_garbage = dense(20);
        for j in 1..20 {
            for i in 0..j {
                upper_garbage[(i, j)] = f64::NAN;
            }
        }
        let mut s = SymmetricMatrix::from_lower(&upper_garbage).unwrap();
        assert_eq!(s.to_dense(), dense(20));
        assert_eq!(s.first_non_finite(), None);
        s.set(3, 5, 2.5);
        s.set(17, 2, -1.0);
        assert_eq!((s.get(5, 3), s[(3, 5)]), (2.5, 2.5));
        assert_eq!((s.get(2, 17), s[(17, 2)]), (-1.0, -1.0));
        let d = s.to_dense();
        assert_eq!(d, d.transpose());
        s.set(19, 11, f64::INFINITY);
        assert_eq!(s.first_non_finite(), Some((19, 11)));
        // Column by column: an entry of an earlier column comes first, wherever it is stored.
        s.set(4, 15, f64::NAN);
        assert_eq!(s.first_non_finite(), Some((15, 4)));
        assert!(SymmetricMatrix::from_lower(&DMatrix::zeros(3, 4)).is_err());
    }
}
