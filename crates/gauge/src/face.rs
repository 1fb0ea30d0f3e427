//! Front-view drawing (being written).
