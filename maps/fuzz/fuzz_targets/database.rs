//! The database reader on arbitrary bytes written to a temporary `database.db`: opening and
//! reading every table must give results or errors, never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use reloc_pdr_maps::colmap::database::Database;

fuzz_target!(|data: &[u8]| {
    let Ok(dir) = tempfile::tempdir() else { return };
    let path = dir.path().join("database.db");
    if std::fs::write(&path, data).is_err() {
        return;
    }
    let Ok(db) = Database::open(&path) else { return };
    let _ = db.cameras();
    if let Ok(images) = db.images() {
        for id in images.keys().take(16) {
            let _ = db.keypoints(*id);
            let _ = db.descriptors(*id);
        }
    }
    let _ = db.all_matches();
    let _ = db.all_two_view_geometries();
});
