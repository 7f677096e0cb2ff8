//! Hardware adapter (being written).
