//! Scripted packing pipeline (being written).

pub mod gym;
