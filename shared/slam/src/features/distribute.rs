//! Even spatial distribution of corners by a quad-tree (ORB-SLAM's `DistributeOctTree`):
//! split the region into square-ish nodes, then split nodes holding more than one corner into
//! four until there are as many nodes as wanted (largest nodes first once close to the target),
//! and keep the strongest corner of each node.

use super::fast::Corner;

#[derive(Debug, Clone, Copy)]
struct Node {
    x0: f32,
    y0: f32,
    x1: f32,
    y1: f32,
    start: u32,
    end: u32,
}

impl Node {
    fn count(&self) -> u32 {
        self.end - self.start
    }
}

/// Reusable buffers of the quad-tree.
#[derive(Debug, Default)]
pub(crate) struct Distributor {
    nodes: Vec<Node>,
    next: Vec<Node>,
    order: Vec<u32>,
    tmp: Vec<u32>,
    splittable: Vec<usize>,
    children: Vec<Node>,
}

impl Distributor {
    /// Reserves room for `corners` candidates and a target of `n` picks (the node lists stay
    /// below `4n` plus the initial columns), so steady-state runs do not allocate.
    pub fn reserve(&mut self, corners: usize, n: usize) {
        let nodes = 4 * n + 32;
        self.order.reserve(corners);
        self.tmp.reserve(corners);
        self.nodes.reserve(nodes);
        self.next.reserve(nodes);
        self.splittable.reserve(nodes);
        self.children.reserve(32);
    }

    /// Picks at most `n` corners spread over the box `[x0, x1) × [y0, y1)`; writes their indices
    /// (into `corners`, ascending) to `out`.
    pub fn run(&mut self, corners: &[Corner], bounds: [f32; 4], n: usize, out: &mut Vec<u32>) {
        out.clear();
        if corners.is_empty() || n == 0 {
            return;
        }
        let [x0, y0, x1, y1] = bounds;
        self.order.clear();
        self.order.extend(0..corners.len() as u32);
        self.tmp.resize(corners.len(), 0);
        // Initial nodes: as many columns as the box is wider than high.
        let n_ini = (((x1 - x0) / (y1 - y0)).round() as usize).clamp(1, 32);
        let hx = (x1 - x0) / n_ini as f32;
        self.nodes.clear();
        self.nodes.push(Node {
            x0,
            y0,
            x1,
            y1,
            start: 0,
            end: corners.len() as u32,
        });
        if n_ini > 1 {
            let root = self.nodes[0];
            self.nodes.clear();
            let col = |c: &Corner| (((c.x as f32 - x0) / hx) as usize).min(n_ini - 1);
            self.partition(
                corners,
                root,
                n_ini,
                |c| col(c),
                |i| {
                    let xa = x0 + hx * i as f32;
                    (xa, y0, if i + 1 == n_ini { x1 } else { xa + hx }, y1)
                },
            );
            let mut kids = std::mem::take(&mut self.children);
            self.nodes.append(&mut kids);
            self.children = kids;
        }
        self.grow(corners, n);
        self.pick(corners, n, out);
    }

    /// Splits nodes until there are at least `n` or no node holds more than one corner.
    fn grow(&mut self, corners: &[Corner], n: usize) {
        loop {
            if self.nodes.len() >= n {
                return;
            }
            self.splittable.clear();
            self.splittable
                .extend((0..self.nodes.len()).filter(|&i| self.nodes[i].count() > 1));
            if self.splittable.is_empty() {
                return;
            }
            if self.nodes.len() + 3 * self.splittable.len() < n {
                self.next.clear();
                for i in 0..self.nodes.len() {
                    let node = self.nodes[i];
                    if node.count() > 1 {
                        self.split(corners, node);
                        self.next.extend_from_slice(&self.children);
                    } else {
                        self.next.push(node);
                    }
                }
                std::mem::swap(&mut self.nodes, &mut self.next);
            } else {
                // Close to the target: split the most populated nodes first.
                let nodes = &self.nodes;
                self.splittable
                    .sort_by_key(|&i| (std::cmp::Reverse(nodes[i].count()), i));
                for k in 0..self.splittable.len() {
                    if self.nodes.len() >= n {
                        return;
                    }
                    let i = self.splittable[k];
                    self.split(corners, self.nodes[i]);
                    // `split` yields at least one child: it replaces the node in place.
                    self.nodes[i] = self.children[0];
                    for c in 1..self.children.len() {
                        let child = self.children[c];
                        self.nodes.push(child);
                    }
                }
            }
        }
    }

    /// Splits `node` into its non-empty quadrants, written to `self.children`.
    fn split(&mut self, corners: &[Corner], node: Node) {
        let mx = 0.5 * (node.x0 + node.x1);
        let my = 0.5 * (node.y0 + node.y1);
        let quad = |c: &Corner| (((c.y as f32) >= my) as usize) * 2 + ((c.x as f32) >= mx) as usize;
        self.partition(corners, node, 4, quad, |q| {
            let (xa, xb) = if q & 1 == 0 {
                (node.x0, mx)
            } else {
                (mx, node.x1)
            };
            let (ya, yb) = if q & 2 == 0 {
                (node.y0, my)
            } else {
                (my, node.y1)
            };
            (xa, ya, xb, yb)
        });
    }

    /// Stable partition of `node`'s corner range into `k ≤ 32` parts by `part`; the non-empty
    /// parts become `self.children` with the boxes given by `boxes`.
    fn partition(
        &mut self,
        corners: &[Corner],
        node: Node,
        k: usize,
        part: impl Fn(&Corner) -> usize,
        boxes: impl Fn(usize) -> (f32, f32, f32, f32),
    ) {
        let (s, e) = (node.start as usize, node.end as usize);
        let mut counts = [0u32; 33];
        for &i in &self.order[s..e] {
            counts[part(&corners[i as usize]) + 1] += 1;
        }
        for q in 0..k {
            counts[q + 1] += counts[q];
        }
        let mut fill = counts;
        for &i in &self.order[s..e] {
            let q = part(&corners[i as usize]);
            self.tmp[s + fill[q] as usize] = i;
            fill[q] += 1;
        }
        self.order[s..e].copy_from_slice(&self.tmp[s..e]);
        self.children.clear();
        for q in 0..k {
            let (a, b) = (counts[q], counts[q + 1]);
            if b > a {
                let (x0, y0, x1, y1) = boxes(q);
                self.children.push(Node {
                    x0,
                    y0,
                    x1,
                    y1,
                    start: node.start + a,
                    end: node.start + b,
                });
            }
        }
    }

    /// Strongest corner of every node (first in raster order on ties), the `n` strongest of
    /// those, sorted by index.
    fn pick(&mut self, corners: &[Corner], n: usize, out: &mut Vec<u32>) {
        for node in &self.nodes {
            let range = &self.order[node.start as usize..node.end as usize];
            let mut best = range[0];
            for &i in &range[1..] {
                let (a, b) = (&corners[i as usize], &corners[best as usize]);
                if a.score > b.score || (a.score == b.score && i < best) {
                    best = i;
                }
            }
            out.push(best);
        }
        if out.len() > n {
            out.sort_unstable_by_key(|&i| (std::cmp::Reverse(corners[i as usize].score), i));
            out.truncate(n);
        }
        out.sort_unstable();
    }
}
