//! Unit tests of the trace module.
