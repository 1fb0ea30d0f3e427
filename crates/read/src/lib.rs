//! Reading round pointer gauges from zoomed camera views: the seed paper's monocular
//! pointer reconstruction (MPRA), made more exact and honest about what it cannot read.
//!
//! - [`Reader`]: prepared once per gauge type, then [`Reader::read`] per image, giving a
//!   [`Reading`] with a [`Status`] (`ok`, `uncertain`, `unread`), an uncertainty and, when
//!   not `ok`, the reason.
//! - The stages, each a tested function of its own: [`decode`] (defensive loading),
//!   [`dial`] (circle Hough), [`locate`] (a small dial in a wider view), [`ring`] (the
//!   printed ring's centre, for dials without a template), [`ncc`] (multi-scale zero-mean
//!   NCC), [`features`] (SURF, ORB, RANSAC homography), [`align`] (its dense photometric
//!   refinement), [`polar`] (front-view unwrapping), [`pointer`] (pivot-constrained Hough
//!   and axis fit), [`thin`] (Zhang-Suen), [`scale`] (ticks and value).
//!
//! This crate knows nothing of robots, networks, storage or the simulator (which its tests
//! use to make images).
//!
//! ```no_run
//! use gaugebot_read::{Reader, ReadOptions};
//! let spec = gaugebot_gauge::builtin("paper-type2").unwrap();
//! let reader = Reader::new(spec, ReadOptions::default()).unwrap();
//! let reading = reader.read_file(std::path::Path::new("zoomed.jpg"));
//! println!("{:?} {:?} +/- {:?}", reading.status, reading.value, reading.uncertainty);
//! ```

pub mod align;
pub mod annotate;
pub mod decode;
pub mod dial;
pub mod error;
pub mod features;
pub mod filter;
pub mod gray;
pub mod locate;
pub mod ncc;
pub mod pointer;
pub mod polar;
pub mod reader;
pub mod reading;
pub mod ring;
pub mod scale;
mod simd;
pub mod template;
pub mod thin;

#[cfg(test)]
mod test_support;

pub use error::ReadError;
pub use reader::{ReadOptions, Reader};
pub use reading::{Reading, Status};
