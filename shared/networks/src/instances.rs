//! Connected object instances of a class map (per class, 4- or 8-connected, minimum area).

/// One connected region of a single class.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Class id.
    pub class: u8,
    /// Pixel count.
    pub area: usize,
    /// Bounding box `[x0, y0, x1, y1]` (inclusive).
    pub bbox: [usize; 4],
    /// Mean pixel position `(u, v)`.
    pub centroid: (f64, f64),
}

/// Labels connected components of equal class. Pixels of `ignore_class` (e.g. background)
/// and components smaller than `min_area` get label 0; the others get `1 + index` into the
/// returned instances. `labels` is resized to the map and overwritten.
pub fn connected_instances(
    classes: &[u8],
    (w, h): (usize, usize),
    connectivity: u8,
    min_area: usize,
    ignore_class: Option<u8>,
    labels: &mut Vec<u32>,
) -> Vec<Instance> {
    labels.clear();
    labels.resize(w * h, 0);
    let mut instances = Vec::new();
    let mut stack = Vec::new();
    let mut members = Vec::new();
    let mut visited = vec![false; w * h];
    let eight = connectivity == 8;
    for start in 0..w * h {
        if visited[start] || Some(classes[start]) == ignore_class {
            continue;
        }
        let class = classes[start];
        visited[start] = true;
        stack.push(start);
        members.clear();
        while let Some(p) = stack.pop() {
            members.push(p);
            let (x, y) = ((p % w) as isize, (p / w) as isize);
            for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if (dx == 0 && dy == 0) || (!eight && dx != 0 && dy != 0) {
                        continue;
                    }
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                        continue;
                    }
                    let q = ny as usize * w + nx as usize;
                    if !visited[q] && classes[q] == class {
                        visited[q] = true;
                        stack.push(q);
                    }
                }
            }
        }
        if members.len() < min_area {
            continue;
        }
        let id = instances.len() as u32 + 1;
        let mut bbox = [usize::MAX, usize::MAX, 0, 0];
        let (mut su, mut sv) = (0.0, 0.0);
        for &p in &members {
            let (x, y) = (p % w, p / w);
            labels[p] = id;
            bbox = [
                bbox[0].min(x),
                bbox[1].min(y),
                bbox[2].max(x),
                bbox[3].max(y),
            ];
            su += x as f64;
            sv += y as f64;
        }
        let n = members.len() as f64;
        instances.push(Instance {
            class,
            area: members.len(),
            bbox,
            centroid: (su / n, sv / n),
        });
    }
    instances
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonal_pixels_join_only_with_eight_connectivity() {
        // 1 0 0
        // 0 1 0
        // 0 0 2
        let m = [1, 0, 0, 0, 1, 0, 0, 0, 2];
        let mut labels = Vec::new();
        let four = connected_instances(&m, (3, 3), 4, 1, Some(0), &mut labels);
        assert_eq!(four.len(), 3);
        let eight = connected_instances(&m, (3, 3), 8, 1, Some(0), &mut labels);
        assert_eq!(eight.len(), 2);
        assert_eq!(eight[0].area, 2);
        assert_eq!(labels[0], labels[4]);
        let big = connected_instances(&m, (3, 3), 8, 2, Some(0), &mut labels);
        assert_eq!(big.len(), 1);
        assert_eq!(labels[8], 0);
    }
}
