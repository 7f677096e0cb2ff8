//! Scripted packing pipeline (being written).
