//! The same seed gives byte-identical images whatever the thread count.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly on bad fixtures

use gaugebot_sim::{RenderOptions, SceneRequest, View, render_frame};

fn small(view: View) -> SceneRequest {
    SceneRequest {
        view,
        size_px: [192, 108],
        ..SceneRequest::default()
    }
}

const OPTIONS: RenderOptions = RenderOptions {
    samples_per_axis: 2,
    texture_size_px: 256,
};

fn render_in_pool(threads: usize, seed: u64, view: View) -> Vec<u8> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        render_frame(seed, &small(view), &OPTIONS)
            .unwrap()
            .image
            .into_raw()
    })
}

#[test]
fn same_seed_same_bytes_on_one_or_two_threads() {
    for (seed, view) in [(5, View::Wide), (6, View::Zoomed)] {
        let one = render_in_pool(1, seed, view);
        let two = render_in_pool(2, seed, view);
        assert!(one == two, "seed {seed}: thread count changed the image");
        assert!(
            one == render_in_pool(2, seed, view),
            "seed {seed}: a second run differs"
        );
    }
}

#[test]
fn different_seeds_differ() {
    assert_ne!(
        render_in_pool(2, 1, View::Wide),
        render_in_pool(2, 2, View::Wide)
    );
}
