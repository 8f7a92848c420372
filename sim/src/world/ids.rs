//! Robot ids in one arena, found through a hash table of arena offsets.

use fleetsim_proto::RobotSpec;
use foldhash::fast::RandomState;
use hashbrown::HashTable;
use std::hash::BuildHasher;

/// Arena entry header: the id's length (ids are at most 64 bytes) and a mark for a
/// despawned robot's entry, then the robot's slot index (4 bytes, little-endian).
const LEN: u8 = 0x7f;
const DEAD: u8 = 0x80;
const HEADER: usize = 5;

/// Robot ids in one arena, and a hash table of the arena offsets of the live ones.
#[derive(Debug, Default)]
pub(super) struct Ids {
    pub(super) bytes: Vec<u8>,
    /// Bytes of dead entries.
    pub(super) dead: usize,
    pub(super) table: HashTable<u32>,
    pub(super) hasher: RandomState,
}

/// The arena bytes these robots' ids take.
fn entries_len(specs: &[RobotSpec]) -> usize {
    specs.iter().map(|s| HEADER + s.id.len()).sum()
}

fn entry_len(bytes: &[u8], at: usize) -> usize {
    HEADER + usize::from(bytes[at] & LEN)
}

/// The id bytes of the entry at `at`: what the table hashes and compares.
fn entry_key(bytes: &[u8], at: u32) -> &[u8] {
    let at = at as usize;
    &bytes[at + HEADER..at + entry_len(bytes, at)]
}

fn entry_id(bytes: &[u8], at: u32) -> &str {
    // Ids are validated ASCII.
    std::str::from_utf8(entry_key(bytes, at)).unwrap_or("")
}

fn entry_slot(bytes: &[u8], at: u32) -> u32 {
    let at = at as usize + 1;
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

impl Ids {
    pub(super) fn get(&self, at: u32) -> &str {
        entry_id(&self.bytes, at)
    }

    /// The slot of the robot whose id is at `at`.
    pub(super) fn slot(&self, at: u32) -> u32 {
        entry_slot(&self.bytes, at)
    }

    pub(super) fn find(&self, id: &str) -> Option<u32> {
        let id = id.as_bytes();
        let hash = self.hasher.hash_one(id);
        self.table
            .find(hash, |&at| entry_key(&self.bytes, at) == id)
            .copied()
    }

    /// Whether the arena's u32 offsets can address these robots' ids too.
    pub(super) fn can_hold(&self, specs: &[RobotSpec]) -> bool {
        self.bytes.len().saturating_add(entries_len(specs)) <= u32::MAX as usize
    }

    /// Room for these robots' ids, so that a large batch grows the arena and the table
    /// once.
    pub(super) fn reserve(&mut self, specs: &[RobotSpec]) {
        self.bytes.reserve(entries_len(specs));
        let Ids {
            bytes,
            table,
            hasher,
            ..
        } = self;
        table.reserve(specs.len(), |&a| hasher.hash_one(entry_key(bytes, a)));
    }

    /// Add a new id (at most 64 bytes); returns its offset.
    pub(super) fn insert(&mut self, id: &str, slot: u32) -> u32 {
        let at = self.bytes.len() as u32;
        self.bytes.push(id.len() as u8 & LEN);
        self.bytes.extend_from_slice(&slot.to_le_bytes());
        self.bytes.extend_from_slice(id.as_bytes());
        self.index(at);
        at
    }

    pub(super) fn index(&mut self, at: u32) {
        let Ids {
            bytes,
            table,
            hasher,
            ..
        } = self;
        table.insert_unique(hasher.hash_one(entry_key(bytes, at)), at, |&a| {
            hasher.hash_one(entry_key(bytes, a))
        });
    }

    pub(super) fn remove(&mut self, id: &str) {
        let id = id.as_bytes();
        let hash = self.hasher.hash_one(id);
        let Ids { bytes, table, .. } = self;
        if let Ok(e) = table.find_entry(hash, |&at| entry_key(bytes, at) == id) {
            let (at, _) = e.remove();
            let at = at as usize;
            self.dead += entry_len(bytes, at);
            bytes[at] |= DEAD;
        }
    }

    /// Whether dead entries take enough room to compact the arena.
    pub(super) fn wasteful(&self) -> bool {
        self.dead > 1 << 16 && 2 * self.dead > self.bytes.len()
    }

    /// Drop the dead entries; `moved(slot, at)` is told each live id's new offset.
    pub(super) fn compact(&mut self, mut moved: impl FnMut(u32, u32)) {
        let old = std::mem::take(&mut self.bytes);
        self.bytes.reserve(old.len() - self.dead);
        self.table.clear();
        let mut at = 0;
        while at < old.len() {
            let n = entry_len(&old, at);
            if old[at] & DEAD == 0 {
                let to = self.bytes.len() as u32;
                self.bytes.extend_from_slice(&old[at..at + n]);
                self.index(to);
                moved(entry_slot(&old, at as u32), to);
            }
            at += n;
        }
        self.dead = 0;
    }
}
