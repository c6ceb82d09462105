//! (design: to be written.)
