//! Scripted packing pipeline (being written).

pub mod correction;
pub mod noise;
pub mod push;
