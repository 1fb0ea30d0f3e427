//! Brute-force descriptor matching with Lowe's ratio test and an optional cross-check:
//! Euclidean distance for SURF (only between descriptors with the same sign of the
//! Laplacian), Hamming distance for ORB.
//!
//! Each query descriptor is matched independently (in parallel with rayon) and the results
//! are collected in query order, so the output does not depend on the number of threads.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::orb::OrbDescriptor;
use super::surf::SurfDescriptor;

/// Matching settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MatchOptions {
    /// Lowe's ratio: a match is kept if its distance is below `ratio` times the distance to
    /// the second-nearest train descriptor. 1 keeps every nearest neighbour.
    pub ratio: f32,
    /// Also require the query to be the train descriptor's nearest neighbour among all
    /// queries.
    pub cross_check: bool,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions {
            ratio: 0.75,
            cross_check: false,
        }
    }
}

/// A match of query descriptor `query` to train descriptor `train` (indices into the two
/// slices) at descriptor distance `distance` (Euclidean for SURF, bits for ORB).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index into the query descriptors.
    pub query: usize,
    /// Index into the train descriptors.
    pub train: usize,
    /// Descriptor distance.
    pub distance: f32,
}

/// Matches SURF descriptors by Euclidean distance; a query is only compared with train
/// descriptors of the same Laplacian sign.
///
/// ```
/// use gaugebot_read::features::matching::{MatchOptions, match_surf};
/// use gaugebot_read::features::surf::SurfDescriptor;
///
/// let unit = |k: usize, sign: bool| {
///     let mut values = [0.0f32; 64];
///     values[k] = 1.0;
///     SurfDescriptor { values, laplacian_positive: sign }
/// };
/// let query = [unit(0, true), unit(1, true)];
/// let train = [unit(1, true), unit(0, false), unit(0, true), unit(2, true)];
/// let matches = match_surf(&query, &train, &MatchOptions { ratio: 0.9, cross_check: true });
/// assert_eq!(matches.iter().map(|m| (m.query, m.train)).collect::<Vec<_>>(), [(0, 2), (1, 0)]);
/// ```
pub fn match_surf(
    query: &[SurfDescriptor],
    train: &[SurfDescriptor],
    options: &MatchOptions,
) -> Vec<Match> {
    // Squared distances are compared (ratio squared); the reported distance is the root.
    let distance = |a: &SurfDescriptor, b: &SurfDescriptor| {
        (a.laplacian_positive == b.laplacian_positive).then(|| a.distance_squared(b))
    };
    let squared = MatchOptions {
        ratio: options.ratio * options.ratio,
        ..*options
    };
    let mut matches = brute_force(query, train, &distance, &squared);
    for m in &mut matches {
        m.distance = m.distance.sqrt();
    }
    matches
}

/// Matches ORB descriptors by Hamming distance.
pub fn match_orb(
    query: &[OrbDescriptor],
    train: &[OrbDescriptor],
    options: &MatchOptions,
) -> Vec<Match> {
    ratio_matches(
        query,
        train,
        two_nearest_hamming,
        two_nearest_hamming,
        options,
    )
}

/// [`two_nearest`] for Hamming distances: integer compares in one tight loop, run with
/// `popcnt` where the CPU has it (the descriptor search is most of the matching time).
fn two_nearest_hamming(
    item: &OrbDescriptor,
    others: &[OrbDescriptor],
) -> Option<((usize, f32), f32)> {
    crate::simd::vectorized(
        #[inline(always)]
        || {
            let (mut best, mut best_j, mut second) = (u32::MAX, usize::MAX, u32::MAX);
            for (j, other) in others.iter().enumerate() {
                let d = item.hamming(other);
                if d < best {
                    second = best;
                    best = d;
                    best_j = j;
                } else if d < second {
                    second = d;
                }
            }
            let second = if second == u32::MAX {
                f32::INFINITY
            } else {
                second as f32
            };
            (best_j != usize::MAX).then_some(((best_j, best as f32), second))
        },
    )
}

/// Lowe's test: the nearest distance `d` is below `ratio` times the second; a ratio of 1 or
/// more keeps every nearest neighbour that is not beaten.
fn passes_ratio(d: f32, second: f32, ratio: f32) -> bool {
    d < ratio * second || (ratio >= 1.0 && d <= second)
}

/// The forward matches whose train descriptor's own nearest query (`nearest_query(train)`,
/// asked only of train descriptors some query chose) is that query.
fn cross_checked(
    forward: Vec<Option<Match>>,
    train_len: usize,
    nearest_query: impl Fn(usize) -> Option<usize> + Sync,
) -> Vec<Match> {
    let mut needed = vec![false; train_len];
    for m in forward.iter().flatten() {
        needed[m.train] = true;
    }
    let backward: Vec<Option<usize>> = (0..train_len)
        .into_par_iter()
        .map(|j| if needed[j] { nearest_query(j) } else { None })
        .collect();
    forward
        .into_iter()
        .flatten()
        .filter(|m| backward[m.train] == Some(m.query))
        .collect()
}

/// The nearest and second-nearest candidates of `item` among `others`: `(index, distance)`
/// and the second distance (infinite if there is none). Ties go to the lower index.
fn two_nearest<D, F>(item: &D, others: &[D], distance: &F) -> Option<((usize, f32), f32)>
where
    F: Fn(&D, &D) -> Option<f32>,
{
    let mut best: Option<(usize, f32)> = None;
    let mut second = f32::INFINITY;
    for (j, other) in others.iter().enumerate() {
        let Some(d) = distance(item, other) else {
            continue;
        };
        match best {
            Some((_, b)) if d >= b => second = second.min(d),
            _ => {
                if let Some((_, b)) = best {
                    second = b;
                }
                best = Some((j, d));
            }
        }
    }
    best.map(|b| (b, second))
}

/// Ratio-tested (and optionally cross-checked) nearest neighbours, in query order.
/// `options.ratio` applies to whatever `distance` returns.
fn brute_force<D, F>(query: &[D], train: &[D], distance: &F, options: &MatchOptions) -> Vec<Match>
where
    D: Sync,
    F: Fn(&D, &D) -> Option<f32> + Sync,
{
    let swapped = |a: &D, b: &D| distance(b, a);
    ratio_matches(
        query,
        train,
        |q, train| two_nearest(q, train, distance),
        |t, query| two_nearest(t, query, &swapped),
        options,
    )
}

/// The rules shared by every descriptor kind: each query's nearest train descriptor
/// (`nearest(query, train)`, with the second distance) passing Lowe's ratio, in query
/// order, and if asked only those whose train descriptor's nearest query
/// (`nearest_back(train, queries)`) is that query.
fn ratio_matches<D, F, B>(
    query: &[D],
    train: &[D],
    nearest: F,
    nearest_back: B,
    options: &MatchOptions,
) -> Vec<Match>
where
    D: Sync,
    F: Fn(&D, &[D]) -> Option<((usize, f32), f32)> + Sync,
    B: Fn(&D, &[D]) -> Option<((usize, f32), f32)> + Sync,
{
    let forward: Vec<Option<Match>> = query
        .par_iter()
        .enumerate()
        .map(|(i, q)| {
            let ((j, d), second) = nearest(q, train)?;
            passes_ratio(d, second, options.ratio).then_some(Match {
                query: i,
                train: j,
                distance: d,
            })
        })
        .collect();
    if !options.cross_check {
        return forward.into_iter().flatten().collect();
    }
    cross_checked(forward, train.len(), |j| {
        nearest_back(&train[j], query).map(|((i, _), _)| i)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::SplitMix64;

    /// The oracle: every pair's distance in a plain double loop, then the same rules.
    fn plain_matches(
        query: &[OrbDescriptor],
        train: &[OrbDescriptor],
        options: &MatchOptions,
    ) -> Vec<Match> {
        let mut out = Vec::new();
        for (i, q) in query.iter().enumerate() {
            let mut distances: Vec<(u32, usize)> = train
                .iter()
                .enumerate()
                .map(|(j, t)| (q.hamming(t), j))
                .collect();
            distances.sort();
            let Some(&(d, j)) = distances.first() else {
                continue;
            };
            let second = distances.get(1).map_or(f32::INFINITY, |s| s.0 as f32);
            if d as f32 >= options.ratio * second {
                continue;
            }
            if options.cross_check {
                let back = query
                    .iter()
                    .enumerate()
                    .map(|(k, p)| (p.hamming(&train[j]), k))
                    .min()
                    .map(|(_, k)| k);
                if back != Some(i) {
                    continue;
                }
            }
            out.push(Match {
                query: i,
                train: j,
                distance: d as f32,
            });
        }
        out
    }

    fn random_descriptors(n: usize, seed: u64) -> Vec<OrbDescriptor> {
        let mut rng = SplitMix64::new(seed);
        (0..n)
            .map(|_| {
                OrbDescriptor([
                    rng.next_u64(),
                    rng.next_u64(),
                    rng.next_u64(),
                    rng.next_u64(),
                ])
            })
            .collect()
    }

    /// Copies of some of `train` with a few bits flipped.
    fn noisy_copies(train: &[OrbDescriptor], seed: u64) -> Vec<OrbDescriptor> {
        let mut rng = SplitMix64::new(seed);
        train
            .iter()
            .step_by(3)
            .map(|d| {
                let mut words = d.0;
                for _ in 0..20 {
                    let bit = (rng.next_u64() % 256) as usize;
                    words[bit / 64] ^= 1 << (bit % 64);
                }
                OrbDescriptor(words)
            })
            .chain(random_descriptors(30, seed + 1))
            .collect()
    }

    #[test]
    fn hamming_matching_agrees_with_plain_loop() {
        let train = random_descriptors(200, 1);
        let query = noisy_copies(&train, 2);
        for cross_check in [false, true] {
            let options = MatchOptions {
                ratio: 0.8,
                cross_check,
            };
            let fast = match_orb(&query, &train, &options);
            assert_eq!(fast, plain_matches(&query, &train, &options));
            // The noisy copies find their originals; random descriptors are rejected.
            assert_eq!(fast.len(), 67);
            assert!(fast.iter().all(|m| m.train == 3 * m.query));
        }
    }

    #[test]
    fn the_hamming_search_breaks_ties_as_the_generic_one() {
        // Few distinct descriptors, many repeated: equal distances everywhere.
        let pool = random_descriptors(4, 7);
        let train: Vec<OrbDescriptor> = (0..40).map(|i| pool[(i * 7 + i / 5) % 4]).collect();
        let query: Vec<OrbDescriptor> = (0..25).map(|i| pool[(i * 3) % 4]).collect();
        let generic = |a: &OrbDescriptor, b: &OrbDescriptor| Some(a.hamming(b) as f32);
        for ratio in [0.8, 1.0] {
            for cross_check in [false, true] {
                let options = MatchOptions { ratio, cross_check };
                assert_eq!(
                    match_orb(&query, &train, &options),
                    brute_force(&query, &train, &generic, &options),
                    "ratio {ratio}, cross-check {cross_check}"
                );
            }
        }
    }

    #[test]
    fn same_result_on_one_thread() {
        let train = random_descriptors(300, 3);
        let query = noisy_copies(&train, 4);
        let options = MatchOptions::default();
        let single = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a pool");
        assert_eq!(
            single.install(|| match_orb(&query, &train, &options)),
            match_orb(&query, &train, &options)
        );
    }

    #[test]
    fn empty_inputs_give_no_matches() {
        let some = random_descriptors(3, 5);
        assert!(match_orb(&[], &some, &MatchOptions::default()).is_empty());
        assert!(match_orb(&some, &[], &MatchOptions::default()).is_empty());
    }

    #[test]
    fn surf_ignores_other_laplacian_sign() {
        let mut a = SurfDescriptor {
            values: [0.125; 64],
            laplacian_positive: true,
        };
        let b = a;
        a.laplacian_positive = false;
        let options = MatchOptions {
            ratio: 1.0,
            cross_check: false,
        };
        assert!(match_surf(&[a], &[b], &options).is_empty());
        let m = match_surf(&[b], &[b], &options);
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].distance, 0.0);
    }
}
