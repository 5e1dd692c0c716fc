//! Reading a recording back with rerun's own decoder: which entities it holds, on which timelines, how many rows.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::Path;

use super::sdk::StoreKind;
use super::sdk::log::{Chunk, LogMsg};
use re_log_encoding::DecoderApp;

use super::RecordError;

/// Rows per entity of the recording store (the blueprint store is counted apart).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EntityContents {
    /// Rows logged on timelines (temporal data).
    pub temporal_rows: u64,
    /// Rows logged as static data.
    pub static_rows: u64,
    /// Timelines its temporal rows carry.
    pub timelines: BTreeSet<String>,
    /// Names of the components seen.
    pub components: BTreeSet<String>,
}

/// What a `.rrd` holds.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordingContents {
    /// Entities of the data store, by path (as rerun prints it: `/robot/tool`).
    pub entities: BTreeMap<String, EntityContents>,
    /// Every timeline of the data store.
    pub timelines: BTreeSet<String>,
    /// Whether a blueprint store came with the recording.
    pub has_blueprint: bool,
    /// Entities of the blueprint store.
    pub blueprint_entities: BTreeSet<String>,
}

impl RecordingContents {
    /// The entity at `path` (with or without the leading `/`).
    pub fn entity(&self, path: &str) -> Option<&EntityContents> {
        let key = if path.starts_with('/') {
            path.to_string()
        } else {
            format!("/{path}")
        };
        self.entities.get(&key)
    }
}

/// Decodes every message of the file at `path`.
pub fn read_recording(path: &Path) -> Result<RecordingContents, RecordError> {
    decode(path, false)
}

/// Decodes the messages of a file that may still be being written (a server saving what it receives): what
/// decodes up to the first incomplete message, which is where the writer had got to.
pub fn read_recording_so_far(path: &Path) -> Result<RecordingContents, RecordError> {
    decode(path, true)
}

fn decode(path: &Path, stop_at_incomplete: bool) -> Result<RecordingContents, RecordError> {
    let file = std::fs::File::open(path).map_err(|source| RecordError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let decode_error = |message: String| RecordError::Decode {
        path: path.to_path_buf(),
        message,
    };
    let mut contents = RecordingContents::default();
    for message in DecoderApp::decode_lazy(BufReader::new(file)) {
        let message = match message {
            Ok(message) => message,
            Err(_) if stop_at_incomplete => break,
            Err(error) => return Err(decode_error(error.to_string())),
        };
        let LogMsg::ArrowMsg(store, arrow) = message else {
            if let LogMsg::SetStoreInfo(info) = &message {
                contents.has_blueprint |= info.info.store_id.kind() == StoreKind::Blueprint;
            }
            continue;
        };
        let chunk =
            Chunk::from_arrow_msg(&arrow).map_err(|error| decode_error(error.to_string()))?;
        let entity_path = chunk.entity_path().to_string();
        if store.kind() == StoreKind::Blueprint {
            contents.has_blueprint = true;
            contents.blueprint_entities.insert(entity_path);
            continue;
        }
        let entry = contents.entities.entry(entity_path).or_default();
        let rows = chunk.num_rows() as u64;
        if chunk.is_static() {
            entry.static_rows += rows;
        } else {
            entry.temporal_rows += rows;
        }
        for name in chunk.timelines().keys() {
            entry.timelines.insert(name.to_string());
            contents.timelines.insert(name.to_string());
        }
        for descriptor in chunk.component_descriptors() {
            entry.components.insert(descriptor.component.to_string());
        }
    }
    Ok(contents)
}
