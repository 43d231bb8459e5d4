//! Test-only reader of the committed PyTorch reference updates (`fixtures/reference/`):
//! `<arch>.json` names each array's shape and offset (in floats) into `<arch>.f32`, the arrays
//! concatenated as little-endian f32.

use std::collections::HashMap;
use std::path::PathBuf;

pub struct Reference {
    arrays: HashMap<String, (Vec<usize>, Vec<f32>)>,
    /// Array names in file order.
    pub names: Vec<String>,
}

impl Reference {
    pub fn load(arch: &str) -> Reference {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/reference");
        let index: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.join(format!("{arch}.json"))).expect("reference index"),
        )
        .expect("reference index JSON");
        let raw = std::fs::read(dir.join(format!("{arch}.f32"))).expect("reference data");
        let floats: Vec<f32> = raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        assert_eq!(floats.len() as u64, index["floats"].as_u64().unwrap());
        let mut arrays = HashMap::new();
        let mut names = Vec::new();
        for a in index["arrays"].as_array().unwrap() {
            let name = a["name"].as_str().unwrap().to_string();
            let shape: Vec<usize> = a["shape"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap() as usize)
                .collect();
            let off = a["offset"].as_u64().unwrap() as usize;
            let len: usize = shape.iter().product();
            arrays.insert(name.clone(), (shape, floats[off..off + len].to_vec()));
            names.push(name);
        }
        Reference { arrays, names }
    }

    pub fn get(&self, name: &str) -> &[f32] {
        &self
            .arrays
            .get(name)
            .unwrap_or_else(|| panic!("no reference array {name}"))
            .1
    }

    pub fn shape(&self, name: &str) -> &[usize] {
        &self.arrays[name].0
    }

    /// The names under `prefix/`, with the prefix removed, in file order.
    pub fn under(&self, prefix: &str) -> Vec<String> {
        let p = format!("{prefix}/");
        self.names
            .iter()
            .filter_map(|n| n.strip_prefix(&p).map(str::to_string))
            .collect()
    }
}
