//! Classical field extraction (spec §6.1). Not yet written.
