//! A deployment's files in `/dev/shm`: who owns them (iceoryx2's shared memory is private to the
//! user who created it, so a command run as another user cannot join; [`wrong_user`] says which
//! user to run as), and removing the one file iceoryx2 0.10 leaves behind after every process
//! of a prefix stopped ([`release_prefix`]).
//!
//! That file is `<prefix><hash>_node.<version>.global_mgmt`, 16 bytes holding a node counter.
//! iceoryx2 creates it with global access (mode 0666, so that any user can create nodes in the
//! domain) and without ownership, so it outlives every process. Nothing else of a stopped
//! deployment stays in `/dev/shm`.

use crate::ipc::{iceoryx_config, IpcError};
use iceoryx2::prelude::*;
use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// Where iceoryx2 keeps its shared-memory files.
pub const SHM_DIR: &str = "/dev/shm";

/// Whether `name` is a file of `prefix` (and not of a longer prefix that starts the same way):
/// iceoryx2 puts a 40-digit hex hash and `_` right after the prefix.
pub fn is_prefix_file(name: &str, prefix: &str) -> bool {
    name.strip_prefix(prefix).is_some_and(|rest| {
        let rest = rest.as_bytes();
        rest.len() > 41 && rest[..40].iter().all(u8::is_ascii_hexdigit) && rest[40] == b'_'
    })
}

/// Whether `name` is the management file of `prefix`.
pub fn is_management_file(name: &str, prefix: &str) -> bool {
    is_prefix_file(name, prefix)
        && name[prefix.len() + 40..].starts_with("_node.")
        && name.ends_with(".global_mgmt")
}

/// The files of `prefix` in `dir`, with their owner and mode.
pub fn prefix_files(dir: &Path, prefix: &str) -> Vec<(String, u32, u32)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<(String, u32, u32)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let meta = e.metadata().ok()?;
            is_prefix_file(&name, prefix).then(|| (name, meta.uid(), meta.mode() & 0o7777))
        })
        .collect();
    files.sort();
    files
}

/// The user id this process runs as.
pub fn current_uid() -> u32 {
    std::fs::metadata("/proc/self").map_or(u32::MAX, |m| m.uid())
}

/// The name of user `uid` in `/etc/passwd`, if it has one.
pub fn user_name(uid: u32) -> Option<String> {
    let passwd = std::fs::read_to_string("/etc/passwd").ok()?;
    passwd.lines().find_map(|line| {
        let mut fields = line.split(':');
        let name = fields.next()?;
        let id: u32 = fields.nth(1)?.parse().ok()?;
        (id == uid).then(|| name.to_owned())
    })
}

/// A user other than `me` owning one of `prefix`'s files in `dir` (the management file is
/// skipped: it is world-writable and says nothing about who runs the deployment).
pub fn foreign_owner(dir: &Path, prefix: &str, me: u32) -> Option<u32> {
    prefix_files(dir, prefix)
        .into_iter()
        .find(|(name, uid, _)| *uid != me && !is_management_file(name, prefix))
        .map(|(_, uid, _)| uid)
}

/// If `prefix`'s shared memory belongs to another user, the sentence that says so and which user
/// to run as.
pub fn wrong_user(dir: &Path, prefix: &str, me: u32) -> Option<String> {
    let owner = foreign_owner(dir, prefix, me)?;
    let named = |uid| user_name(uid).map_or(format!("uid {uid}"), |n| format!("{n} (uid {uid})"));
    let run_as = user_name(owner).unwrap_or_else(|| format!("#{owner}"));
    Some(format!(
        "the shared memory of deployment prefix `{prefix}` in {} belongs to user {}, and this \
         command runs as {}: iceoryx2's files are private to their owner. Run it as that user, \
         e.g. `sudo -u {run_as} bilateral ...` (the systemd units run every service as `bilateral`)",
        dir.display(),
        named(owner),
        named(me),
    ))
}

/// Removes `prefix`'s management file if no node (alive, dead or inaccessible) is left under
/// the prefix, so a stopped deployment leaves nothing in `/dev/shm`. Returns whether it
/// removed it. Call it after the process's own nodes are dropped.
pub fn release_prefix(prefix: &str) -> Result<bool, IpcError> {
    let config = iceoryx_config(prefix)?;
    let mut nodes = 0usize;
    Node::<ipc::Service>::list(&config, |_| {
        nodes += 1;
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Open {
        what: "list nodes under",
        name: prefix.to_owned(),
        reason: format!("{e:?}"),
    })?;
    if nodes > 0 {
        return Ok(false);
    }
    let mut removed = false;
    for (name, _, _) in prefix_files(Path::new(SHM_DIR), prefix) {
        if is_management_file(&name, prefix)
            && std::fs::remove_file(Path::new(SHM_DIR).join(&name)).is_ok()
        {
            removed = true;
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    const HASH: &str = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";

    #[test]
    fn prefix_files_are_told_apart_from_longer_prefixes() {
        let mgmt = format!("lab{HASH}_node.0_10_0.global_mgmt");
        assert!(is_prefix_file(&mgmt, "lab"));
        assert!(is_management_file(&mgmt, "lab"));
        assert!(!is_prefix_file(
            &format!("lab2{HASH}_node.0_10_0.global_mgmt"),
            "lab"
        ));
        assert!(!is_management_file(
            &format!("lab{HASH}_service_x.data"),
            "lab"
        ));
        assert!(!is_prefix_file("lab_notes.txt", "lab"));
        // A longer prefix whose next character is a hex digit is not this prefix's either.
        assert!(!is_prefix_file(&format!("labc{HASH}_x.dynamic"), "lab"));
        assert!(is_prefix_file(&format!("labc{HASH}_x.dynamic"), "labc"));
    }

    #[test]
    fn another_users_files_give_the_user_to_run_as() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join(format!("lab{HASH}_abc.dynamic"));
        std::fs::write(&data, b"x").unwrap();
        let mgmt = dir
            .path()
            .join(format!("lab{HASH}_node.0_10_0.global_mgmt"));
        std::fs::write(&mgmt, b"x").unwrap();
        std::fs::set_permissions(&mgmt, std::fs::Permissions::from_mode(0o666)).unwrap();
        let owner = std::fs::metadata(&data).unwrap().uid();
        // As the owner: nothing to say.
        assert_eq!(wrong_user(dir.path(), "lab", owner), None);
        // As anybody else: the owner is named, with the advice to run as them.
        let other = owner.wrapping_add(4242);
        let message = wrong_user(dir.path(), "lab", other).expect("a foreign owner");
        let name = user_name(owner).unwrap_or_else(|| format!("#{owner}"));
        assert!(message.contains(&format!("sudo -u {name}")), "{message}");
        assert!(message.contains(&format!("uid {owner}")), "{message}");
        assert!(message.contains(&format!("uid {other}")), "{message}");
        // The world-writable management file alone says nothing about the deployment's user.
        std::fs::remove_file(&data).unwrap();
        assert_eq!(foreign_owner(dir.path(), "lab", other), None);
    }
}
