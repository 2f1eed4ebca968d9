//! PCD writer (placeholder).
