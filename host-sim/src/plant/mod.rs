//! (plant: to be written.)
