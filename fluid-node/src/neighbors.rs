//! Cell-linked neighbour search. Cells of side `h` (the solver uses half the largest effective
//! radius) on a fixed box; particles outside the box are clamped into the
//! border cells (still correct, since every candidate is tested by distance).
//! Neighbour lists are kept per fixed-size chunk of particles, built in
//! parallel without a merge copy; the result does not depend on the thread
//! count.

use rayon::prelude::*;

/// Particles per chunk (fixed: results do not depend on the thread count).
pub const CHUNK: usize = 512;

/// A uniform grid of cells with a counting-sorted particle order.
#[derive(Clone, Debug, Default)]
pub struct CellGrid {
    pub lo: [f64; 3],
    pub inv_h: f64,
    pub dims: [usize; 3],
    /// `cell_start[c]..cell_start[c + 1]` indexes `order` for cell c.
    pub cell_start: Vec<u32>,
    pub order: Vec<u32>,
    /// The positions in `order` (the search reads them contiguously).
    pub sorted_pos: Vec<[f64; 3]>,
    cell_of: Vec<u32>,
}

impl CellGrid {
    /// Set the box `lo..hi` with cell side `h` (dimension `dim`).
    pub fn new(lo: [f64; 3], hi: [f64; 3], h: f64, dim: usize) -> Self {
        let mut dims = [1usize; 3];
        for a in 0..dim {
            dims[a] = (((hi[a] - lo[a]) / h).ceil() as usize).max(1);
        }
        Self {
            lo,
            inv_h: 1.0 / h,
            dims,
            ..Default::default()
        }
    }

    #[inline(always)]
    pub fn coords(&self, p: &[f64; 3]) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let v = ((p[a] - self.lo[a]) * self.inv_h).floor();
            // NaN → 0 (the caller detects NaN separately).
            c[a] = if v > 0.0 {
                (v as usize).min(self.dims[a] - 1)
            } else {
                0
            };
        }
        c
    }

    #[inline(always)]
    pub fn key(&self, p: &[f64; 3]) -> u32 {
        let c = self.coords(p);
        (c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])) as u32
    }

    /// Sort particles into cells (counting sort; stable).
    pub fn bin(&mut self, pos: &[[f64; 3]]) {
        let ncell = self.dims[0] * self.dims[1] * self.dims[2];
        self.cell_of.resize(pos.len(), 0);
        let mut cell_of = std::mem::take(&mut self.cell_of);
        let me = &*self;
        cell_of
            .par_iter_mut()
            .zip(pos.par_iter())
            .for_each(|(c, p)| *c = me.key(p));
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        for &c in &cell_of {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.order.resize(pos.len(), 0);
        let mut fill: Vec<u32> = self.cell_start[..ncell].to_vec();
        for (i, &c) in cell_of.iter().enumerate() {
            let f = &mut fill[c as usize];
            self.order[*f as usize] = i as u32;
            *f += 1;
        }
        self.cell_of = cell_of;
        self.sorted_pos.resize(pos.len(), [0.0; 3]);
        let order = &self.order;
        self.sorted_pos
            .par_iter_mut()
            .zip(order.par_iter())
            .for_each(|(q, &i)| *q = pos[i as usize]);
    }
}

/// Neighbour lists of one chunk of particles.
#[derive(Clone, Debug, Default)]
pub struct ChunkList {
    /// Local offsets, `CHUNK + 1` entries (or fewer for the last chunk).
    pub start: Vec<u32>,
    pub list: Vec<u32>,
}

/// Neighbour lists of all particles (empty for particles not asked for).
#[derive(Clone, Debug, Default)]
pub struct Neighbors {
    pub chunks: Vec<ChunkList>,
}

impl Neighbors {
    /// Neighbours of particle i (j ≠ i, within the search radius at build time).
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        let c = &self.chunks[i / CHUNK];
        let k = i % CHUNK;
        &c.list[c.start[k] as usize..c.start[k + 1] as usize]
    }

    /// Total number of stored pairs.
    pub fn pairs(&self) -> usize {
        self.chunks.iter().map(|c| c.list.len()).sum()
    }

    /// Build lists within `radius` for every particle with `want(i)`.
    pub fn build(
        &mut self,
        grid: &CellGrid,
        pos: &[[f64; 3]],
        radius: f64,
        dim: usize,
        want: impl Fn(usize) -> bool + Sync,
    ) {
        let n = pos.len();
        let nchunks = n.div_ceil(CHUNK);
        self.chunks.resize_with(nchunks, ChunkList::default);
        let r2 = radius * radius;
        let d = grid.dims;
        // Cells scanned on each side: enough to cover `radius`.
        let m = ((radius * grid.inv_h) - 1e-9).ceil().max(1.0) as usize;
        self.chunks.par_iter_mut().enumerate().for_each(|(ci, ch)| {
            let i0 = ci * CHUNK;
            let i1 = (i0 + CHUNK).min(n);
            ch.start.clear();
            ch.list.clear();
            ch.start.push(0);
            for (i, &pi) in pos.iter().enumerate().take(i1).skip(i0) {
                if want(i) {
                    let c = grid.coords(&pi);
                    let x0 = c[0].saturating_sub(m);
                    let x1 = (c[0] + m).min(d[0] - 1);
                    let (y0, y1) = (c[1].saturating_sub(m), (c[1] + m).min(d[1] - 1));
                    let (z0, z1) = if dim == 3 {
                        (c[2].saturating_sub(m), (c[2] + m).min(d[2] - 1))
                    } else {
                        (0, 0)
                    };
                    for z in z0..=z1 {
                        for y in y0..=y1 {
                            let row = d[0] * (y + d[1] * z);
                            let s = grid.cell_start[row + x0] as usize;
                            let e = grid.cell_start[row + x1 + 1] as usize;
                            for (&j, pj) in grid.order[s..e].iter().zip(&grid.sorted_pos[s..e]) {
                                let dx = pj[0] - pi[0];
                                let dy = pj[1] - pi[1];
                                let dz = pj[2] - pi[2];
                                if dx * dx + dy * dy + dz * dz < r2 && j as usize != i {
                                    ch.list.push(j);
                                }
                            }
                        }
                    }
                }
                ch.start.push(ch.list.len() as u32);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force() {
        // A jittered 3D cloud, deterministic pseudo-random.
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let pos: Vec<[f64; 3]> = (0..3000)
            .map(|_| [rnd() * 2.0, rnd() * 1.5, rnd() * 1.0 - 0.2])
            .collect();
        let h = 0.21;
        for cell in [h, 0.5 * h, 0.4 * h] {
            let mut g = CellGrid::new([0.0, 0.0, 0.0], [2.0, 1.5, 0.7], cell, 3);
            g.bin(&pos);
            let mut nb = Neighbors::default();
            nb.build(&g, &pos, h, 3, |i| i % 3 != 0);
            check(&nb, &pos, h);
        }
    }

    fn check(nb: &Neighbors, pos: &[[f64; 3]], h: f64) {
        for i in 0..pos.len() {
            let mut got: Vec<u32> = nb.of(i).to_vec();
            got.sort();
            let want: Vec<u32> = if i % 3 == 0 {
                vec![]
            } else {
                (0..pos.len() as u32)
                    .filter(|&j| {
                        let d: f64 = (0..3)
                            .map(|a| (pos[j as usize][a] - pos[i][a]).powi(2))
                            .sum();
                        j as usize != i && d < h * h
                    })
                    .collect()
            };
            assert_eq!(got, want, "particle {i}");
        }
    }
}
