//! glTF
