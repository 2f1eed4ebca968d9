//! Binary morphology and connected components on row-major grids.

/// Binary dilation of `mask` (rows × cols, 0/1) by a `size` × `size` square (the maximum
/// filter; `size` odd), separably with running sums; cells beyond the edges count as 0.
pub fn max_filter(mask: &[u8], rows: usize, cols: usize, size: usize, out: &mut Vec<u8>) {
    let h = size / 2;
    let n = rows * cols;
    out.clear();
    out.resize(n, 0);
    if h == 0 {
        out.copy_from_slice(&mask[..n]);
        return;
    }
    let mut tmp = vec![0u8; n];
    for r in 0..rows {
        let row = &mask[r * cols..(r + 1) * cols];
        let dst = &mut tmp[r * cols..(r + 1) * cols];
        let mut count: u32 = row[..h.min(cols)].iter().map(|&v| u32::from(v)).sum();
        for c in 0..cols {
            if c + h < cols {
                count += u32::from(row[c + h]);
            }
            if c > h {
                count -= u32::from(row[c - h - 1]);
            }
            dst[c] = u8::from(count > 0);
        }
    }
    let mut count = vec![0u32; cols];
    for r in 0..h.min(rows) {
        for (k, v) in count.iter_mut().zip(&tmp[r * cols..(r + 1) * cols]) {
            *k += u32::from(*v);
        }
    }
    for r in 0..rows {
        if r + h < rows {
            for (k, v) in count
                .iter_mut()
                .zip(&tmp[(r + h) * cols..(r + h + 1) * cols])
            {
                *k += u32::from(*v);
            }
        }
        if r > h {
            let old = r - h - 1;
            for (k, v) in count.iter_mut().zip(&tmp[old * cols..(old + 1) * cols]) {
                *k -= u32::from(*v);
            }
        }
        for (o, k) in out[r * cols..(r + 1) * cols].iter_mut().zip(&count) {
            *o = u8::from(*k > 0);
        }
    }
}

fn find(parent: &mut [u32], mut a: u32) -> u32 {
    while parent[a as usize] != a {
        let p = parent[a as usize];
        parent[a as usize] = parent[p as usize];
        a = p;
    }
    a
}

/// 8-connected component labelling of `mask` (rows × cols, non-zero = set) into `labels`:
/// 0 for unset cells, components numbered 1, 2, … in raster order of their first cell.
/// Two passes with union-find. Returns the number of components.
pub fn label_8connected(mask: &[u8], rows: usize, cols: usize, labels: &mut Vec<u32>) -> u32 {
    let n = rows * cols;
    labels.clear();
    labels.resize(n, 0);
    let mut parent: Vec<u32> = vec![0];
    for r in 0..rows {
        for c in 0..cols {
            let i = r * cols + c;
            if mask[i] == 0 {
                continue;
            }
            // Already-visited neighbours: W, NW, N, NE.
            let mut best = 0u32;
            let mut neigh = [0u32; 4];
            if c > 0 {
                neigh[0] = labels[i - 1];
            }
            if r > 0 {
                let up = i - cols;
                if c > 0 {
                    neigh[1] = labels[up - 1];
                }
                neigh[2] = labels[up];
                if c + 1 < cols {
                    neigh[3] = labels[up + 1];
                }
            }
            for &l in &neigh {
                if l != 0 {
                    let root = find(&mut parent, l);
                    best = if best == 0 { root } else { best.min(root) };
                }
            }
            if best == 0 {
                let l = parent.len() as u32;
                parent.push(l);
                labels[i] = l;
            } else {
                for &l in &neigh {
                    if l != 0 {
                        let root = find(&mut parent, l);
                        parent[root as usize] = best;
                    }
                }
                labels[i] = best;
            }
        }
    }
    // Final ids in raster order of each component's first cell.
    let mut final_id = vec![0u32; parent.len()];
    let mut next = 0u32;
    for l in labels.iter_mut() {
        if *l == 0 {
            continue;
        }
        let root = find(&mut parent, *l) as usize;
        if final_id[root] == 0 {
            next += 1;
            final_id[root] = next;
        }
        *l = final_id[root];
    }
    next
}
