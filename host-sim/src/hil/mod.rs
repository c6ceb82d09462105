//! (hil: to be written.)
