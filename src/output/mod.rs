//! Stage 5, output: the verification summary (`report`), its tables (polars, CSV and Parquet),
//! charts (`viz` on plotters, `plots` for the report's figures), documents (HTML and Markdown)
//! and the rerun scenes (`viz::scene`, `viz::rrd`).
//!
//! May use: `sim`, `trace` and `analysis`. Not `learn`.

pub mod document;
pub mod plots;
pub mod report;
pub mod run_file;
pub mod tables;
pub mod viz;
