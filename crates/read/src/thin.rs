//! Zhang-Suen thinning: reduces binary strokes to one-pixel-wide skeletons, so that ticks
//! and the pointer in the unwrapped dial each leave one column of pixels to count.

/// A binary image, row-major, `true` = foreground.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BinaryImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Pixels.
    pub pixels: Vec<bool>,
}

impl BinaryImage {
    /// The pixel at `(x, y)`; outside is background.
    pub fn get(&self, x: isize, y: isize) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.pixels[y as usize * self.width + x as usize]
    }

    /// Foreground pixels in each column.
    pub fn column_counts(&self) -> Vec<usize> {
        (0..self.width)
            .map(|x| {
                (0..self.height)
                    .filter(|&y| self.pixels[y * self.width + x])
                    .count()
            })
            .collect()
    }
}

/// Thins `image` to its Zhang-Suen skeleton (T. Y. Zhang and C. Y. Suen, 1984).
#[allow(
    clippy::nonminimal_bool,
    reason = "the conditions are written as the paper states them"
)]
pub fn zhang_suen(image: &BinaryImage) -> BinaryImage {
    let mut img = image.clone();
    let (w, h) = (img.width as isize, img.height as isize);
    loop {
        let mut changed = false;
        for pass in 0..2 {
            let mut remove = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    if !img.get(x, y) {
                        continue;
                    }
                    // Neighbours P2..P9 clockwise from north.
                    let p = [
                        img.get(x, y - 1),
                        img.get(x + 1, y - 1),
                        img.get(x + 1, y),
                        img.get(x + 1, y + 1),
                        img.get(x, y + 1),
                        img.get(x - 1, y + 1),
                        img.get(x - 1, y),
                        img.get(x - 1, y - 1),
                    ];
                    let b = p.iter().filter(|&&v| v).count();
                    if !(2..=6).contains(&b) {
                        continue;
                    }
                    let a = (0..8).filter(|&i| !p[i] && p[(i + 1) % 8]).count();
                    if a != 1 {
                        continue;
                    }
                    let (p2, p4, p6, p8) = (p[0], p[2], p[4], p[6]);
                    let ok = if pass == 0 {
                        !(p2 && p4 && p6) && !(p4 && p6 && p8)
                    } else {
                        !(p2 && p4 && p8) && !(p2 && p6 && p8)
                    };
                    if ok {
                        remove.push((y * w + x) as usize);
                    }
                }
            }
            changed |= !remove.is_empty();
            for i in remove {
                img.pixels[i] = false;
            }
        }
        if !changed {
            return img;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bars(width: usize, height: usize, bars: &[(usize, usize)]) -> BinaryImage {
        let mut pixels = vec![false; width * height];
        for y in 1..height - 1 {
            for &(x0, x1) in bars {
                for x in x0..x1 {
                    pixels[y * width + x] = true;
                }
            }
        }
        BinaryImage {
            width,
            height,
            pixels,
        }
    }

    #[test]
    fn thick_vertical_bars_thin_to_single_columns() {
        let img = bars(40, 12, &[(5, 10), (20, 23)]);
        let thin = zhang_suen(&img);
        let counts = thin.column_counts();
        // Thinning shortens a bar by about half its width at each end.
        let columns: Vec<usize> = (0..40).filter(|&x| counts[x] >= 3).collect();
        assert_eq!(columns.len(), 2, "{counts:?}");
        assert!(
            (6..=8).contains(&columns[0]) && (20..=22).contains(&columns[1]),
            "{columns:?}"
        );
    }

    #[test]
    fn skeleton_is_a_subset_and_idempotent() {
        let img = bars(30, 10, &[(3, 9), (14, 15)]);
        let thin = zhang_suen(&img);
        assert!(thin.pixels.iter().zip(&img.pixels).all(|(t, i)| !t || *i));
        assert_eq!(zhang_suen(&thin), thin);
    }
}
