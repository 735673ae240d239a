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
            // Truncation is the floor here (v > 0); without `floor`, which
            // is a library call on the baseline x86-64 target. NaN → 0 (the
            // caller detects NaN separately).
            let v = (p[a] - self.lo[a]) * self.inv_h;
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

impl CellGrid {
    /// Where the search (`Neighbors::build` with `radius`) can reach a
    /// particle with `seed(i)`, for the positions `pos` just binned.
    pub fn reach(&self, pos: &[[f64; 3]], radius: f64, seed: impl Fn(usize) -> bool) -> Reach {
        // Coarse cells of m × m × m search cells (m: the cells scanned on
        // each side, so m cells span at least `radius`): a seed within
        // `radius` of a particle is in its coarse cell or an adjacent one.
        let m = scan_cells(radius, self.inv_h);
        let mut r = Reach::default();
        for a in 0..3 {
            r.to_coarse[a] = (0..self.dims[a]).map(|c| (c / m) as u32).collect();
            r.dims[a] = self.dims[a].div_ceil(m);
        }
        let d = r.dims;
        let mut seeds = vec![false; d[0] * d[1] * d[2]];
        for (i, p) in pos.iter().enumerate() {
            if seed(i) {
                seeds[r.index(self, p)] = true;
            }
        }
        r.mark = vec![false; seeds.len()];
        let lo = |k: usize| k.saturating_sub(1);
        for z in 0..d[2] {
            for y in 0..d[1] {
                for x in 0..d[0] {
                    if !seeds[x + d[0] * (y + d[1] * z)] {
                        continue;
                    }
                    for zz in lo(z)..=(z + 1).min(d[2] - 1) {
                        for yy in lo(y)..=(y + 1).min(d[1] - 1) {
                            let row = d[0] * (yy + d[1] * zz);
                            r.mark[row + lo(x)..=row + (x + 1).min(d[0] - 1)].fill(true);
                        }
                    }
                }
            }
        }
        r
    }
}

/// The result of `CellGrid::reach`.
#[derive(Clone, Debug, Default)]
pub struct Reach {
    to_coarse: [Vec<u32>; 3],
    dims: [usize; 3],
    mark: Vec<bool>,
}

impl Reach {
    #[inline(always)]
    fn index(&self, grid: &CellGrid, p: &[f64; 3]) -> usize {
        let c = grid.coords(p);
        let t = &self.to_coarse;
        let (x, y, z) = (t[0][c[0]], t[1][c[1]], t[2][c[2]]);
        x as usize + self.dims[0] * (y as usize + self.dims[1] * z as usize)
    }

    /// False only when the particle at `p` has no seed within the radius
    /// (true can be a false alarm: the test is by coarse cells).
    #[inline(always)]
    pub fn near(&self, grid: &CellGrid, p: &[f64; 3]) -> bool {
        self.mark[self.index(grid, p)]
    }
}

/// Cells scanned on each side of a particle's own cell for `radius`.
fn scan_cells(radius: f64, inv_h: f64) -> usize {
    ((radius * inv_h) - 1e-9).ceil().max(1.0) as usize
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

    /// Particle i's part of a per-pair array laid out like the lists (one
    /// vector per chunk, aligned with its list).
    #[inline(always)]
    pub fn pair_slice<'a, T>(&self, per_pair: &'a [Vec<T>], i: usize) -> &'a [T] {
        let c = &self.chunks[i / CHUNK];
        let k = i % CHUNK;
        &per_pair[i / CHUNK][c.start[k] as usize..c.start[k + 1] as usize]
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
        let m = scan_cells(radius, grid.inv_h);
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
                    // Room for every candidate, then a branch-free append
                    // (about one candidate in four is a neighbour, so a
                    // branch per candidate is mispredicted often).
                    let mut total = 0;
                    for z in z0..=z1 {
                        for y in y0..=y1 {
                            let row = d[0] * (y + d[1] * z);
                            total += (grid.cell_start[row + x1 + 1] - grid.cell_start[row + x0])
                                as usize;
                        }
                    }
                    let len0 = ch.list.len();
                    ch.list.resize(len0 + total, 0);
                    let out = &mut ch.list[len0..];
                    let mut k = 0;
                    for z in z0..=z1 {
                        for y in y0..=y1 {
                            let row = d[0] * (y + d[1] * z);
                            let s = grid.cell_start[row + x0] as usize;
                            let e = grid.cell_start[row + x1 + 1] as usize;
                            for (&j, pj) in grid.order[s..e].iter().zip(&grid.sorted_pos[s..e]) {
                                let dx = pj[0] - pi[0];
                                let dy = pj[1] - pi[1];
                                let dz = pj[2] - pi[2];
                                out[k] = j;
                                k += (dx * dx + dy * dy + dz * dz < r2 && j as usize != i) as usize;
                            }
                        }
                    }
                    ch.list.truncate(len0 + k);
                }
                ch.start.push(ch.list.len() as u32);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic uniform numbers in [0, 1) (a 64-bit LCG).
    fn uniform(mut s: u64) -> impl FnMut() -> f64 {
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn matches_brute_force() {
        // A jittered 3D cloud, deterministic pseudo-random.
        let mut rnd = uniform(12345);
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

    #[test]
    fn reach_marks_every_particle_within_the_radius_of_a_seed() {
        let mut rnd = uniform(777);
        // Some particles outside the box (clamped into its border cells).
        let pos: Vec<[f64; 3]> = (0..4000)
            .map(|_| [rnd() * 2.2 - 0.1, rnd() * 1.5, rnd() * 1.0 - 0.2])
            .collect();
        let h = 0.21;
        // Seeds: a few particles in the left quarter, and a few isolated
        // ones spread through the box (so that the dilation is needed on
        // every side of a seed).
        let seed =
            |i: usize, p: &[f64; 3]| (i.is_multiple_of(7) && p[0] < 0.5) || i.is_multiple_of(601);
        for (dim, cell) in [(3, 0.5 * h), (3, h), (2, 0.4 * h)] {
            let pos: Vec<[f64; 3]> = pos
                .iter()
                .map(|p| [p[0], p[1], if dim == 3 { p[2] } else { 0.0 }])
                .collect();
            let mut g = CellGrid::new([0.0, 0.0, 0.0], [2.0, 1.5, 0.7], cell, dim);
            g.bin(&pos);
            let near = g.reach(&pos, h, |i| seed(i, &pos[i]));
            // The contract with the search: an unmarked particle's full
            // list holds no seed.
            let mut nb = Neighbors::default();
            nb.build(&g, &pos, h, dim, |_| true);
            let (mut marked, mut unmarked) = (0, 0);
            for i in 0..pos.len() {
                let close = (0..pos.len()).any(|j| {
                    let d: f64 = (0..3).map(|a| (pos[j][a] - pos[i][a]).powi(2)).sum();
                    seed(j, &pos[j]) && j != i && d < h * h
                });
                if near.near(&g, &pos[i]) {
                    marked += 1;
                } else {
                    unmarked += 1;
                    assert!(!close, "particle {i} has a seed within h but is not marked");
                    assert!(
                        nb.of(i)
                            .iter()
                            .all(|&j| !seed(j as usize, &pos[j as usize])),
                        "particle {i} is not marked but its list holds a seed"
                    );
                }
            }
            // It must also leave particles out, or it saves nothing.
            assert!(unmarked > 500 && marked > 0, "{marked} / {unmarked}");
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
