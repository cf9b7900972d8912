//! Why SCHED_FIFO was refused, when the reason is the cgroup's RT budget: kernels built with
//! CONFIG_RT_GROUP_SCHED refuse SCHED_FIFO (EPERM, even to root) in a cpu cgroup whose
//! `cpu.rt_runtime_us` is 0, which is where a systemd service lands unless
//! `eha-rt-budget` (ExecStartPre of ehad.service) gave it a budget. For the scheduling line
//! of `ehactl status` after an EPERM; see daemon/SERVICE.md.

use std::path::{Path, PathBuf};

/// The explanation for this process, if its cgroup is the reason.
pub fn explain() -> Option<String> {
    let cgroup = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let mounts = std::fs::read_to_string("/proc/self/mounts").ok()?;
    explain_from(&cgroup, &mounts, |p| std::fs::read_to_string(p).ok())
}

/// As [`explain`], from the text of /proc/self/cgroup and /proc/self/mounts and a file reader.
pub fn explain_from(
    proc_cgroup: &str,
    proc_mounts: &str,
    read: impl Fn(&Path) -> Option<String>,
) -> Option<String> {
    let value = |p: &Path| read(p).map(|s| s.trim().to_string());
    if value(Path::new("/proc/sys/kernel/sched_rt_runtime_us")).as_deref() == Some("-1") {
        return None; // RT throttling off: no group budgets apply.
    }
    let lines: Vec<(&str, &str, &str)> = proc_cgroup
        .lines()
        .filter_map(|l| {
            let mut it = l.splitn(3, ':');
            Some((it.next()?, it.next()?, it.next()?))
        })
        .collect();
    let has_cpu = |ctrls: &str| ctrls.split(',').any(|c| c == "cpu");
    if let Some(&(_, _, path)) = lines.iter().find(|(_, c, _)| has_cpu(c)) {
        // cgroup v1: the hierarchy with the cpu controller.
        let mount = proc_mounts.lines().find_map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            (f.len() > 3 && f[2] == "cgroup" && has_cpu(f[3])).then(|| f[1])
        })?;
        let file = PathBuf::from(mount)
            .join(path.trim_start_matches('/'))
            .join("cpu.rt_runtime_us");
        return (value(&file)?.as_str() == "0").then(|| {
            format!(
                "cpu cgroup {path} has no RT budget ({} = 0, CONFIG_RT_GROUP_SCHED); \
                 ehad.service gives it one with eha-rt-budget, see SERVICE.md",
                file.display()
            )
        });
    }
    let &(_, _, path) = lines.iter().find(|(h, c, _)| *h == "0" && c.is_empty())?;
    let root_controls = value(Path::new("/sys/fs/cgroup/cgroup.subtree_control"))?;
    (path != "/" && root_controls.split_whitespace().any(|c| c == "cpu")).then(|| {
        format!(
            "cgroup v2 {path} with the cpu controller enabled: no RT budget for non-root \
             cgroups (CONFIG_RT_GROUP_SCHED); boot with rt_group_sched=0 or set \
             kernel.sched_rt_runtime_us=-1, see SERVICE.md"
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HYBRID_MOUNTS: &str = "\
tmpfs /sys/fs/cgroup tmpfs rw,relatime,mode=755 0 0
cgroup /sys/fs/cgroup/cpu,cpuacct cgroup rw,relatime,cpu,cpuacct 0 0
cgroup /sys/fs/cgroup/cpuset cgroup rw,relatime,cpuset 0 0
cgroup2 /sys/fs/cgroup/unified cgroup2 rw,relatime 0 0
";

    fn files<'a>(entries: &'a [(&'a str, &'a str)]) -> impl Fn(&Path) -> Option<String> + 'a {
        move |p| {
            entries
                .iter()
                .find(|(k, _)| Path::new(k) == p)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn v1_service_cgroup_without_budget_is_explained() {
        let cg =
            "3:cpuset:/\n2:cpu,cpuacct:/system.slice/ehad.service\n0::/system.slice/ehad.service\n";
        let f = [(
            "/sys/fs/cgroup/cpu,cpuacct/system.slice/ehad.service/cpu.rt_runtime_us",
            "0\n",
        )];
        let why = explain_from(cg, HYBRID_MOUNTS, files(&f)).unwrap();
        assert!(
            why.contains("/system.slice/ehad.service") && why.contains("= 0"),
            "{why}"
        );
        let f = [(
            "/sys/fs/cgroup/cpu,cpuacct/system.slice/ehad.service/cpu.rt_runtime_us",
            "500000\n",
        )];
        assert_eq!(explain_from(cg, HYBRID_MOUNTS, files(&f)), None);
        // Throttling off: no group budget applies whatever the file says.
        let f = [
            (
                "/sys/fs/cgroup/cpu,cpuacct/system.slice/ehad.service/cpu.rt_runtime_us",
                "0",
            ),
            ("/proc/sys/kernel/sched_rt_runtime_us", "-1\n"),
        ];
        assert_eq!(explain_from(cg, HYBRID_MOUNTS, files(&f)), None);
    }

    #[test]
    fn v2_with_the_cpu_controller_is_explained_and_the_root_is_not() {
        let mounts = "cgroup2 /sys/fs/cgroup cgroup2 rw 0 0\n";
        let f = [(
            "/sys/fs/cgroup/cgroup.subtree_control",
            "cpuset cpu io memory pids\n",
        )];
        let why = explain_from("0::/system.slice/ehad.service\n", mounts, files(&f)).unwrap();
        assert!(
            why.contains("cgroup v2") && why.contains("rt_group_sched=0"),
            "{why}"
        );
        assert_eq!(explain_from("0::/\n", mounts, files(&f)), None);
        let f = [(
            "/sys/fs/cgroup/cgroup.subtree_control",
            "cpuset io memory pids\n",
        )];
        assert_eq!(
            explain_from("0::/system.slice/ehad.service\n", mounts, files(&f)),
            None
        );
    }

    #[test]
    fn this_process_gets_an_answer_without_panicking() {
        // Whatever this machine's layout, the call reads what it can and returns.
        let _ = explain();
    }
}
