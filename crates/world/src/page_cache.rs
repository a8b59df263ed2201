//! The memory a paged world keeps what it has read in: imagery tiles, map-index chunks and
//! terrain meshes, read from the package as they are needed and held within one budget, the
//! least recently used out first. One cache for all, so that `--world-memory-mb` bounds the world's bytes
//! in memory whatever the flight asks for.

use std::any::Any;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::package::PackageError;

/// The memory a paged world keeps its imagery tiles, map-index chunks and terrain meshes in
/// unless told otherwise, bytes: 512 MiB, a quarter of a 2 GiB companion computer (a Raspberry
/// Pi or a Jetson Nano class board), leaving the rest to the renderer, the filter and the
/// autopilot's own processes.
pub const DEFAULT_WORLD_MEMORY_BYTES: usize = 512 << 20;

/// What is paged: an imagery tile (layer, tile), a map-index chunk (level, chunk) or a
/// terrain tile's mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum PageKey {
    ImageryTile(usize, usize),
    MapChunk(usize, usize),
    TerrainTile(usize),
}

/// What paging has done so far, for benchmarks and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PagingStats {
    /// Pages (imagery tiles, map-index chunks and terrain meshes) read from the files.
    pub reads: usize,
    /// Pages dropped to stay within the budget.
    pub evictions: usize,
    /// The most bytes of pages held at once.
    pub peak_bytes: usize,
}

type Page = Arc<dyn Any + Send + Sync>;

#[derive(Default)]
struct Held {
    pages: HashMap<PageKey, (Page, usize, u64)>,
    bytes: usize,
    clock: u64,
    stats: PagingStats,
}

/// Pages held within `budget_bytes`.
pub(crate) struct PageCache {
    budget_bytes: usize,
    held: Mutex<Held>,
}

impl std::fmt::Debug for PageCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PageCache")
            .field("budget_bytes", &self.budget_bytes)
            .field("stats", &self.stats())
            .finish()
    }
}

impl PageCache {
    pub(crate) fn new(budget_bytes: usize) -> Self {
        Self {
            budget_bytes,
            held: Mutex::new(Held::default()),
        }
    }

    pub(crate) fn budget_bytes(&self) -> usize {
        self.budget_bytes
    }

    pub(crate) fn stats(&self) -> PagingStats {
        self.lock().stats
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Held> {
        // A panic while the cache was held leaves it consistent (every step below completes
        // or changes nothing), so a poisoned lock is taken as it is.
        self.held.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The page `key` where it is held (made the most recently used), else None.
    pub(crate) fn held<T: Any + Send + Sync>(&self, key: PageKey) -> Option<Arc<T>> {
        let mut held = self.lock();
        held.clock += 1;
        let now = held.clock;
        let (page, _, used) = held.pages.get_mut(&key)?;
        *used = now;
        page.clone().downcast::<T>().ok()
    }

    /// The page `key`, read by `read` (which also says its size in bytes) if it is not held;
    /// pages least recently used are dropped until the held bytes are within the budget (the
    /// page just asked for is always kept). The read runs without the lock, so readers of
    /// other pages do not wait on it.
    pub(crate) fn get<T: Any + Send + Sync>(
        &self,
        key: PageKey,
        read: impl FnOnce() -> Result<(T, usize), PackageError>,
    ) -> Result<Arc<T>, PackageError> {
        if let Some(page) = self.held(key) {
            return Ok(page);
        }
        let (value, size) = read()?;
        let page = Arc::new(value);
        let mut held = self.lock();
        held.clock += 1;
        let now = held.clock;
        if let Some((_, old_size, _)) = held.pages.insert(key, (page.clone(), size, now)) {
            held.bytes -= old_size;
        }
        held.bytes += size;
        held.stats.reads += 1;
        while held.bytes > self.budget_bytes && held.pages.len() > 1 {
            let Some(oldest) = held
                .pages
                .iter()
                .filter(|(k, _)| **k != key)
                .min_by_key(|(_, (_, _, used))| *used)
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some((_, dropped, _)) = held.pages.remove(&oldest) {
                held.bytes -= dropped;
                held.stats.evictions += 1;
            }
        }
        held.stats.peak_bytes = held.stats.peak_bytes.max(held.bytes);
        Ok(page)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pages of either kind share the budget; the least recently used goes first, and a page
    /// read again after it went is read again.
    #[test]
    fn pages_of_both_kinds_share_the_budget_least_recently_used_first() {
        let cache = PageCache::new(250);
        let reads = std::cell::Cell::new(0);
        let page = |key, tag: u8| {
            cache
                .get(key, || {
                    reads.set(reads.get() + 1);
                    Ok((vec![tag; 100], 100))
                })
                .map(|p| p[0])
        };
        assert_eq!(page(PageKey::ImageryTile(0, 0), 1).ok(), Some(1));
        assert_eq!(page(PageKey::MapChunk(0, 0), 2).ok(), Some(2));
        assert_eq!(page(PageKey::ImageryTile(0, 0), 9).ok(), Some(1), "held");
        assert_eq!(reads.get(), 2);
        // A third page is over the budget: the map chunk, least recently used, goes.
        assert_eq!(page(PageKey::ImageryTile(0, 1), 3).ok(), Some(3));
        let stats = cache.stats();
        assert_eq!(
            (stats.reads, stats.evictions, stats.peak_bytes),
            (3, 1, 200)
        );
        assert_eq!(page(PageKey::MapChunk(0, 0), 4).ok(), Some(4), "read again");
        assert_eq!(
            page(PageKey::ImageryTile(0, 1), 8).ok(),
            Some(3),
            "still held"
        );
        assert_eq!(cache.stats().evictions, 2);
    }
}
