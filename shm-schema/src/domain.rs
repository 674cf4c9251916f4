//! Where a daemon and its clients meet: the *domain*, one folder holding every iceoryx2 file
//! of the daemons a user (or a group sharing them) runs, plus a name prefix for the shared
//! memory objects iceoryx2 puts in `/dev/shm`.
//!
//! Who may command a robot: its daemon's owner and, when the daemon was started with
//! `--group G`, the members of `G`. Nobody else: the domain folder is the owner's alone (0700),
//! or the owner's and the group's (2770, group `G`), and every other file iceoryx2 creates in it
//! or in `/dev/shm` is owner-only.
//!
//! | domain | root | for |
//! |---|---|---|
//! | [`Domain::for_user`] | `$MIMIC_IPC_ROOT`, else `$XDG_RUNTIME_DIR/mimic` when that folder is the user's, else `/tmp/mimic-<uid>` | the user's own daemons |
//! | [`Domain::for_group`] | `$MIMIC_IPC_ROOT`, else `/tmp/mimic-group-<gid>` | daemons started with `--group` |
//!
//! Daemon and client compute the same domain from the same inputs (this module), so both
//! sides agree without a configuration file; [`Domain::config`] is the iceoryx2 configuration
//! every node of mimic is built with.

use std::ffi::CString;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Environment variable that overrides the domain's root folder (daemon and clients alike).
pub const ROOT_ENV: &str = "MIMIC_IPC_ROOT";

/// Mode of a user's domain folder: the owner only.
const USER_MODE: u32 = 0o700;
/// Mode of a group's domain folder: owner and group, new files and folders inherit the group.
const GROUP_MODE: u32 = 0o2770;

/// Who shares a domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// The owner alone.
    Owner,
    /// The owner and the members of this group.
    Group(u32),
}

/// One domain: its root folder, its shared-memory prefix and who shares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Domain {
    root: PathBuf,
    prefix: String,
    access: Access,
}

/// Why a domain cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum DomainError {
    /// The folder (or an object in it) belongs to someone who did not share it with us.
    #[error("permission denied: {path} belongs to {owner}; only its owner, or the members of the group a daemon was started for (`mimicd --group G`, then `mimic --group G`), may command its robots")]
    PermissionDenied {
        /// What was refused.
        path: PathBuf,
        /// Its owner, as a user name or uid.
        owner: String,
    },
    /// The folder is not safe to use: not a folder, or open to others.
    #[error("{path}: {why}; remove it or set {ROOT_ENV} to another folder")]
    Unsafe {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The root cannot hold iceoryx2's files (too long, or characters iceoryx2 refuses).
    #[error(
        "{path}: not usable as an iceoryx2 root ({why}); set {ROOT_ENV} to a short absolute path"
    )]
    BadRoot {
        /// The folder.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// No such group.
    #[error("no group named {0:?} (see /etc/group, or give a numeric gid)")]
    UnknownGroup(String),
    /// An I/O error.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

fn uid() -> u32 {
    // SAFETY: getuid cannot fail.
    unsafe { libc::getuid() }
}

/// The name of user `uid` (its number when it has none).
pub fn user_name(uid: u32) -> String {
    let mut buf = vec![0 as libc::c_char; 4096];
    // SAFETY: a zeroed passwd is a valid out value; the buffer outlives the call.
    let mut pw: libc::passwd = unsafe { std::mem::zeroed() };
    let mut out: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: every pointer is valid for the call; getpwuid_r writes only within `buf`.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pw, buf.as_mut_ptr(), buf.len(), &mut out) };
    if rc == 0 && !out.is_null() {
        // SAFETY: on success pw_name points to a NUL-terminated string inside `buf`.
        let name = unsafe { std::ffi::CStr::from_ptr(pw.pw_name) };
        format!("{} (uid {uid})", name.to_string_lossy())
    } else {
        format!("uid {uid}")
    }
}

/// The gid of a group given by name or number.
pub fn group_id(group: &str) -> Result<u32, DomainError> {
    if let Ok(gid) = group.parse::<u32>() {
        return Ok(gid);
    }
    let name = CString::new(group).map_err(|_| DomainError::UnknownGroup(group.to_string()))?;
    let mut buf = vec![0 as libc::c_char; 1 << 16];
    // SAFETY: a zeroed group is a valid out value; the buffer outlives the call.
    let mut gr: libc::group = unsafe { std::mem::zeroed() };
    let mut out: *mut libc::group = std::ptr::null_mut();
    // SAFETY: every pointer is valid for the call; getgrnam_r writes only within `buf`.
    let rc = unsafe {
        libc::getgrnam_r(
            name.as_ptr(),
            &mut gr,
            buf.as_mut_ptr(),
            buf.len(),
            &mut out,
        )
    };
    if rc == 0 && !out.is_null() {
        Ok(gr.gr_gid)
    } else {
        Err(DomainError::UnknownGroup(group.to_string()))
    }
}

/// Whether this process belongs to group `gid` (effective or supplementary).
pub fn in_group(gid: u32) -> bool {
    // SAFETY: getegid cannot fail; getgroups writes at most `n` entries into the buffer.
    unsafe {
        if libc::getegid() == gid {
            return true;
        }
        let n = libc::getgroups(0, std::ptr::null_mut());
        if n <= 0 {
            return false;
        }
        let mut groups = vec![0 as libc::gid_t; n as usize];
        let n = libc::getgroups(n, groups.as_mut_ptr());
        n > 0 && groups[..n as usize].contains(&gid)
    }
}

/// The shared-memory prefix of the domain at `root`: distinct roots never share a name in
/// `/dev/shm` (FNV-1a of the root's bytes).
fn prefix_of(root: &Path) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in root.as_os_str().as_encoded_bytes() {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("mimic{h:016x}_")
}

impl Domain {
    pub(crate) fn at(root: PathBuf, access: Access) -> Domain {
        let prefix = prefix_of(&root);
        Domain {
            root,
            prefix,
            access,
        }
    }

    fn env_root() -> Option<PathBuf> {
        std::env::var_os(ROOT_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    }

    /// The calling user's domain (see the module docs for where it lives).
    pub fn for_user() -> Domain {
        let root = Self::env_root().unwrap_or_else(|| {
            let runtime = std::env::var_os("XDG_RUNTIME_DIR")
                .map(PathBuf::from)
                .filter(|d| {
                    // Only the user's own runtime folder: an inherited one (su, sudo) is not.
                    std::fs::metadata(d).is_ok_and(|m| m.is_dir() && m.uid() == uid())
                });
            match runtime {
                Some(d) => d.join("mimic"),
                None => PathBuf::from(format!("/tmp/mimic-{}", uid())),
            }
        });
        Domain::at(root, Access::Owner)
    }

    /// The domain shared by the members of group `gid`.
    pub fn for_group(gid: u32) -> Domain {
        let root =
            Self::env_root().unwrap_or_else(|| PathBuf::from(format!("/tmp/mimic-group-{gid}")));
        Domain::at(root, Access::Group(gid))
    }

    /// [`Domain::for_group`] of `group` (a name or a gid), else [`Domain::for_user`].
    pub fn select(group: Option<&str>) -> Result<Domain, DomainError> {
        match group {
            Some(g) => Ok(Domain::for_group(group_id(g)?)),
            None => Ok(Domain::for_user()),
        }
    }

    /// The root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Who shares the domain.
    pub fn access(&self) -> Access {
        self.access
    }

    /// The prefix of every shared-memory object of the domain.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The mode the root folder must have.
    fn root_mode(&self) -> u32 {
        match self.access {
            Access::Owner => USER_MODE,
            Access::Group(_) => GROUP_MODE,
        }
    }

    /// Creates the root folder if it is missing (the daemon's side), and checks it: a folder of
    /// ours, open to the group of a group domain and to nobody else.
    pub fn prepare(&self) -> Result<(), DomainError> {
        let io = |source| DomainError::Io {
            path: self.root.clone(),
            source,
        };
        match std::fs::DirBuilder::new()
            .mode(self.root_mode() & 0o777)
            .create(&self.root)
        {
            Ok(()) => {
                // The mode given to mkdir is masked by the umask; set it exactly, and the group.
                if let Access::Group(gid) = self.access {
                    chown_group(&self.root, gid).map_err(io)?;
                }
                std::fs::set_permissions(
                    &self.root,
                    std::fs::Permissions::from_mode(self.root_mode()),
                )
                .map_err(io)?;
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
                return Err(self.denied(&self.root));
            }
            Err(e) => return Err(io(e)),
        }
        self.check(true)
    }

    /// Checks that this process may use an existing domain (the client's side). `Ok(false)`:
    /// the root does not exist, so no daemon serves anything in it.
    pub fn check_access(&self) -> Result<bool, DomainError> {
        match std::fs::symlink_metadata(&self.root) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
                Err(self.denied(&self.root))
            }
            Err(e) => Err(DomainError::Io {
                path: self.root.clone(),
                source: e,
            }),
            Ok(_) => self.check(false).map(|()| true),
        }
    }

    /// The refusal for `path`, naming its owner.
    pub fn denied(&self, path: &Path) -> DomainError {
        let owner = std::fs::symlink_metadata(path)
            .or_else(|_| std::fs::symlink_metadata(path.parent().unwrap_or(path)))
            .map(|m| user_name(m.uid()))
            .unwrap_or_else(|_| "another user".to_string());
        DomainError::PermissionDenied {
            path: path.to_path_buf(),
            owner,
        }
    }

    fn check(&self, owner_only: bool) -> Result<(), DomainError> {
        let m = std::fs::symlink_metadata(&self.root).map_err(|source| DomainError::Io {
            path: self.root.clone(),
            source,
        })?;
        let unsafe_root = |why: String| DomainError::Unsafe {
            path: self.root.clone(),
            why,
        };
        if !m.is_dir() {
            return Err(unsafe_root("not a folder (a symlink or a file)".into()));
        }
        let mode = m.mode() & 0o7777;
        if mode & 0o007 != 0 {
            return Err(unsafe_root(format!("open to every user (mode {mode:04o})")));
        }
        let mine = m.uid() == uid();
        match self.access {
            Access::Owner => {
                if !mine {
                    return Err(self.denied(&self.root));
                }
                if mode & 0o077 != 0 {
                    return Err(unsafe_root(format!(
                        "open to its group (mode {mode:04o}); a user's domain is 0700"
                    )));
                }
            }
            Access::Group(gid) => {
                if owner_only && !mine {
                    return Err(self.denied(&self.root));
                }
                if m.gid() != gid || mode & 0o070 != 0o070 {
                    return Err(unsafe_root(format!(
                        "not shared with group {gid} (group {}, mode {mode:04o}); a group's domain is 2770",
                        m.gid()
                    )));
                }
                if !mine && !in_group(gid) {
                    return Err(self.denied(&self.root));
                }
            }
        }
        self.config_checked().map(|_| ())
    }

    fn config_checked(&self) -> Result<iceoryx2::config::Config, DomainError> {
        use iceoryx2::prelude::{FileName, SemanticString};
        let bad = |why: String| DomainError::BadRoot {
            path: self.root.clone(),
            why,
        };
        let text = self.root.to_str().ok_or_else(|| bad("not UTF-8".into()))?;
        if !self.root.is_absolute() {
            return Err(bad("not an absolute path".into()));
        }
        let mut with_slash = text.to_string();
        if !with_slash.ends_with('/') {
            with_slash.push('/');
        }
        let root = iceoryx2::prelude::Path::new(with_slash.as_bytes())
            .map_err(|e| bad(format!("{e:?}")))?;
        let prefix = FileName::new(self.prefix.as_bytes()).map_err(|e| bad(format!("{e:?}")))?;
        let mut config = iceoryx2::config::Config::default();
        config.global.set_root_path(&root);
        config.global.prefix = prefix;
        // Dead nodes are cleaned by the daemon alone (at start and every second), which first
        // removes the files iceoryx2's own cleanup cannot see; iceoryx2's automatic cleanups
        // (in every process, on node creation and destruction and on opening a service) would
        // stall on such a node, half-clean it and leave it for good.
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        Ok(config)
    }

    /// The iceoryx2 configuration of the domain: its root and prefix, dead nodes left to the
    /// daemon's cleanup, iceoryx2's defaults otherwise. Every node of mimic is built with it
    /// (`NodeBuilder::config`), and nodes are listed with it.
    ///
    /// # Panics
    /// Never for a domain that passed [`Domain::prepare`] or [`Domain::check_access`]; for
    /// others it falls back to iceoryx2's default root (which then refuses what it cannot do).
    pub fn config(&self) -> iceoryx2::config::Config {
        self.config_checked().unwrap_or_default()
    }

    /// The name of instance `instance`'s e-stop line in `/dev/shm` (see [`crate::estop`]).
    pub fn estop_name(&self, instance: &str) -> String {
        format!("/{}estop_{instance}", self.prefix)
    }

    /// Gives a file or folder of the domain to its group and opens it to the group as to the
    /// owner (read, write, and search for folders), keeping everything else. Nothing for a
    /// user's domain.
    pub fn share(&self, path: &Path) -> std::io::Result<()> {
        let Access::Group(gid) = self.access else {
            return Ok(());
        };
        let m = std::fs::symlink_metadata(path)?;
        if m.file_type().is_symlink() {
            return Ok(());
        }
        if m.gid() != gid {
            chown_group(path, gid)?;
        }
        let mode = m.mode() & 0o7777;
        let owner = (mode >> 6) & 0o7;
        let mut wanted = mode | (owner << 3);
        if m.is_dir() {
            wanted |= 0o2070;
        }
        if wanted != mode {
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(wanted))?;
        }
        Ok(())
    }
}

/// File names of iceoryx2's static storages (written once, then made owner read-only).
const STATIC_STORAGE_SUFFIXES: [&str; 4] = [".service", ".details", ".service_tag", ".port_tag"];

impl Domain {
    /// Shares every finished file of this process's user in the domain (its folder tree and its
    /// objects in `/dev/shm`) with the domain's group ([`Domain::share`]); returns how many it
    /// changed. Nothing for a user's domain.
    ///
    /// iceoryx2 0.10 creates every file owner-only (0600, static storage 0400) with no option
    /// to do otherwise, so in a group's domain each process opens its own files to the group
    /// after creating them. Files still being created are left alone: iceoryx2 marks them by
    /// their mode (write-only while a shared-memory object or monitor is set up, 0600 while a
    /// static storage is written) and reads the mode to tell "still starting" from "ready".
    pub fn share_own_files(&self) -> usize {
        if self.access == Access::Owner {
            return 0;
        }
        let me = uid();
        let mut changed = 0;
        let mut visit = |path: &Path, m: &std::fs::Metadata| {
            if m.uid() != me || m.file_type().is_symlink() {
                return;
            }
            let mode = m.mode() & 0o7777;
            let owner = (mode >> 6) & 0o7;
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default();
            let in_creation = !m.is_dir()
                && (owner == 0o2
                    || (owner == 0o6 && STATIC_STORAGE_SUFFIXES.iter().any(|s| name.ends_with(s))));
            let group_ok = (mode >> 3) & 0o7 == owner && m.gid() == self.group_gid();
            let shared = group_ok && (!m.is_dir() || mode & 0o2000 != 0);
            if !in_creation && !shared && self.share(path).is_ok() {
                changed += 1;
            }
        };
        let mut stack = vec![self.root.clone()];
        while let Some(dir) = stack.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for e in entries.flatten() {
                let path = e.path();
                if let Ok(m) = std::fs::symlink_metadata(&path) {
                    if m.is_dir() {
                        stack.push(path.clone());
                    }
                    visit(&path, &m);
                }
            }
        }
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    let path = e.path();
                    if let Ok(m) = std::fs::symlink_metadata(&path) {
                        visit(&path, &m);
                    }
                }
            }
        }
        changed
    }

    fn group_gid(&self) -> u32 {
        match self.access {
            Access::Group(g) => g,
            Access::Owner => u32::MAX,
        }
    }

    /// Whether this process's user owns the domain's root (for a group's domain: the daemon's
    /// user, as opposed to a member of the group).
    pub fn is_owner(&self) -> bool {
        std::fs::symlink_metadata(&self.root).is_ok_and(|m| m.uid() == uid())
    }
}

/// Changes the group of `path` (the owner stays).
fn chown_group(path: &Path, gid: u32) -> std::io::Result<()> {
    std::os::unix::fs::lchown(path, None, Some(gid))
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::SemanticString;

    #[test]
    fn distinct_roots_never_share_a_prefix() {
        let a = Domain::at(PathBuf::from("/tmp/mimic-0"), Access::Owner);
        let b = Domain::at(PathBuf::from("/tmp/mimic-1000"), Access::Owner);
        assert_ne!(a.prefix(), b.prefix());
        assert!(a.prefix().starts_with("mimic") && a.prefix().ends_with('_'));
        assert_eq!(a.estop_name("x"), format!("/{}estop_x", a.prefix()));
    }

    #[test]
    fn a_users_domain_is_created_private_and_checked() {
        let dir = std::env::temp_dir().join(format!("mimic-domain-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let d = Domain::at(dir.clone(), Access::Owner);
        assert!(!d.check_access().unwrap(), "missing root: no daemon");
        d.prepare().unwrap();
        let m = std::fs::metadata(&dir).unwrap();
        assert_eq!(m.mode() & 0o7777, 0o700);
        assert!(d.check_access().unwrap());
        let cfg = d.config();
        assert!(cfg
            .global
            .root_path()
            .as_bytes()
            .starts_with(dir.to_str().unwrap().as_bytes()));
        assert_eq!(cfg.global.prefix.as_bytes(), d.prefix().as_bytes());
        // Opened to others, it is refused with the reason.
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let e = d.check_access().unwrap_err().to_string();
        assert!(e.contains("open to every user"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn groups_resolve_by_name_and_number() {
        assert_eq!(group_id("0").unwrap(), 0);
        assert_eq!(group_id("root").unwrap(), 0);
        assert!(group_id("no-such-group-mimic").is_err());
    }
}
