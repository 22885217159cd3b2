//! What the benches that start the node processes share (`#[path]`-included by each).

use std::path::{Path, PathBuf};

/// The benches' error type.
pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// The repository root (the nodes' configs name their files relative to it).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Writes `<root>/<from>` to `dir/<name>` with `edits` applied, each a replacement that must
/// apply (a bench that silently ran the unedited config would measure something else).
pub fn edited_config(
    dir: &Path,
    from: &str,
    name: &str,
    edits: &[(&str, &str)],
) -> Result<PathBuf, Error> {
    let mut text = std::fs::read_to_string(root().join(from))?;
    for (a, b) in edits {
        if !text.contains(a) {
            return Err(format!("{from} has no `{a}`: update this bench").into());
        }
        text = text.replace(a, b);
    }
    let path = dir.join(name);
    std::fs::write(&path, text)?;
    Ok(path)
}

/// The arguments of `handguide node sim --realtime` with `config` and `scenario`,
/// listening on `listen` and dialling `connect`.
pub fn node_sim_realtime_args(
    config: &Path,
    scenario: &Path,
    listen: String,
    connect: impl IntoIterator<Item = String>,
) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "node".into(),
        "sim".into(),
        "--config".into(),
        config.display().to_string(),
        "--realtime".into(),
        "--scenario".into(),
        scenario.display().to_string(),
        "--listen".into(),
        listen,
    ];
    for ep in connect {
        args.extend(["--connect".into(), ep]);
    }
    args
}

/// Starts `cmd` (a node, maybe behind a wrapper) with `args` from the repository root,
/// logging warnings to `log`, stdin and stdout closed.
pub fn spawn_node(
    cmd: &mut std::process::Command,
    args: &[String],
    log: &Path,
) -> Result<std::process::Child, Error> {
    use std::process::Stdio;
    Ok(cmd
        .args(args)
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log)?)
        .spawn()?)
}
