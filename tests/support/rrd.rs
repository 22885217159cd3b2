//! Reads an `.rrd` back with rerun's own decoder (`re_log_encoding`), for tests/viz_rrd.rs and
//! tests/monitor.rs: per entity path, static and temporal rows, `sim_time` values, timelines,
//! component descriptors, texts, translations and scalars.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use handguide::viz::paths;
use re_log_encoding::DecoderApp;
use re_sdk::StoreKind;
use re_sdk::log::{Chunk, LogMsg};

/// What one entity path holds in a recording.
#[derive(Debug, Default)]
pub struct Entity {
    /// Rows logged static.
    pub static_rows: usize,
    /// Distinct `sim_time` values (ns) of its temporal rows.
    pub sim_times: BTreeSet<i64>,
    /// Rows on some timeline.
    pub temporal_rows: usize,
    /// Component descriptors (`Transform3D:translation`, ...).
    pub components: BTreeSet<String>,
    /// Timelines other than `sim_time` seen.
    pub timelines: BTreeSet<String>,
    /// Texts of `TextLog` and `TextDocument` rows, in file order (chunks are not in time
    /// order: see [`Entity::texts_in_time_order`]).
    pub texts: Vec<String>,
    /// The same with each row's `log_time` (ns since the epoch) and `sim_time`, if any.
    pub timed_texts: Vec<(Option<i64>, Option<i64>, String)>,
    /// `Transform3D` translations with the row's `sim_time` (`None`: no sim_time).
    pub translations: Vec<(Option<i64>, [f32; 3])>,
    /// `Scalars` values, in file order.
    pub scalars: Vec<f64>,
}

impl Entity {
    /// Whether a component of `archetype` is logged here.
    pub fn has(&self, archetype: &str) -> bool {
        self.components.iter().any(|c| c.contains(archetype))
    }

    /// Texts ordered by `log_time` (then `sim_time`; the sort is stable, so rows logged at the
    /// same instant keep their order).
    pub fn texts_in_time_order(&self) -> Vec<&str> {
        let mut v: Vec<&(Option<i64>, Option<i64>, String)> = self.timed_texts.iter().collect();
        v.sort_by_key(|(log, sim, _)| (*log, *sim));
        v.into_iter().map(|(_, _, t)| t.as_str()).collect()
    }

    /// Translations sorted by `sim_time`.
    pub fn translations_by_sim_time(&self) -> Vec<(i64, [f32; 3])> {
        let mut v: Vec<(i64, [f32; 3])> = self
            .translations
            .iter()
            .filter_map(|(t, p)| t.map(|t| (t, *p)))
            .collect();
        v.sort_by_key(|(t, _)| *t);
        v
    }
}

/// Every entity of the recording store of `path` (the blueprint store is counted, and must
/// be there: the default layout travels with every recording).
pub fn read_rrd(path: &Path) -> BTreeMap<String, Entity> {
    let reader = BufReader::new(File::open(path).unwrap());
    let mut entities: BTreeMap<String, Entity> = BTreeMap::new();
    let mut arrow_msgs = 0;
    let mut blueprint_msgs = 0;
    for msg in DecoderApp::decode_lazy(reader) {
        let LogMsg::ArrowMsg(store, arrow) = msg.unwrap() else {
            continue;
        };
        if store.kind() != StoreKind::Recording {
            blueprint_msgs += 1;
            continue;
        }
        arrow_msgs += 1;
        let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
        let name = chunk.entity_path().to_string();
        let e = entities
            .entry(name.trim_start_matches('/').to_string())
            .or_default();
        for d in chunk.component_descriptors() {
            e.components.insert(format!("{d:?}"));
        }
        let mut row_sim_times: Vec<Option<i64>> = vec![None; chunk.num_rows()];
        let mut row_log_times: Vec<Option<i64>> = vec![None; chunk.num_rows()];
        if chunk.is_static() {
            e.static_rows += chunk.num_rows();
        } else {
            e.temporal_rows += chunk.num_rows();
            for (timeline, column) in chunk.timelines() {
                if timeline.as_str() == paths::SIM_TIME {
                    let times = column.times_raw();
                    e.sim_times.extend(times.iter().copied());
                    for (slot, t) in row_sim_times.iter_mut().zip(times.iter()) {
                        *slot = Some(*t);
                    }
                } else {
                    if timeline.as_str() == paths::LOG_TIME {
                        for (slot, t) in row_log_times.iter_mut().zip(column.times_raw().iter()) {
                            *slot = Some(*t);
                        }
                    }
                    e.timelines.insert(timeline.to_string());
                }
            }
        }
        let texts = text_lines(&chunk);
        for (i, t) in texts.iter().enumerate() {
            let (log, sim) = (
                row_log_times.get(i).copied().flatten(),
                row_sim_times.get(i).copied().flatten(),
            );
            e.timed_texts.push((log, sim, t.clone()));
        }
        e.texts.extend(texts);
        let translation = re_sdk_types::archetypes::Transform3D::descriptor_translation().component;
        for (t, batch) in row_sim_times
            .iter()
            .zip(chunk.iter_slices::<[f32; 3]>(translation))
        {
            if let Some(p) = batch.first() {
                e.translations.push((*t, *p));
            }
        }
        let scalars = re_sdk_types::archetypes::Scalars::descriptor_scalars().component;
        for batch in chunk.iter_slices::<f64>(scalars) {
            e.scalars.extend(batch.iter().copied());
        }
    }
    assert!(arrow_msgs > 0, "no data messages in {}", path.display());
    assert!(
        blueprint_msgs > 0,
        "no default blueprint in {}",
        path.display()
    );
    entities
}

/// The `TextLog` and `TextDocument` texts of a chunk, via its string component iterator.
fn text_lines(chunk: &Chunk) -> Vec<String> {
    [
        re_sdk_types::archetypes::TextLog::descriptor_text(),
        re_sdk_types::archetypes::TextDocument::descriptor_text(),
    ]
    .into_iter()
    .flat_map(|d| {
        chunk
            .iter_slices::<String>(d.component)
            .flat_map(|texts| texts.into_iter().map(|t| t.to_string()).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    })
    .collect()
}

/// A fresh path for `name` in the target's tmp dir.
pub fn temp_rrd(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}-{}.rrd", std::process::id()));
    let _ = std::fs::remove_file(&path);
    path
}

/// The entity at `p`, or a panic naming what there is.
pub fn get<'a>(entities: &'a BTreeMap<String, Entity>, p: &str) -> &'a Entity {
    entities
        .get(p)
        .unwrap_or_else(|| panic!("entity `{p}` missing; have {:?}", entities.keys()))
}
