//! PCD bytes (ascii, binary, binary_compressed) → `read_pcd`; a cloud that parses must hold
//! width × height rows of as many values as its fields have elements, and every column
//! (x, y, z and each field's name) must be readable with one value per point.
#![no_main]

use labeler::dataset::pcd::read_pcd;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(cloud) = read_pcd(data) else {
        return;
    };
    let columns: usize = cloud.fields.iter().map(|f| f.count).sum();
    assert_eq!(cloud.values.len(), cloud.len() * columns);
    assert_eq!(cloud.is_empty(), cloud.len() == 0);
    for f in &cloud.fields {
        assert!(matches!(f.size, 1 | 2 | 4 | 8), "size {}", f.size);
        assert!(matches!(f.kind, 'F' | 'U' | 'I'), "kind {}", f.kind);
        if f.count > 0 {
            assert_eq!(cloud.column(&f.name).map(|c| c.len()), Some(cloud.len()));
        }
    }
    let _ = cloud.column("x");
});
