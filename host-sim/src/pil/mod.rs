//! (pil: to be written.)
