//! The on-disk format of a synthgen dataset (see `SPEC.md`).
