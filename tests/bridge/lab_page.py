"""A Python handle on lab_page_driver.mjs: the browser lab page in headless Chromium, one command at a time."""
import json
import os
import shutil
import subprocess

HERE = os.path.dirname(os.path.abspath(__file__))
NODE = shutil.which("node") or "/usr/bin/node"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


# The browser shares this 2-core host with the software Crazyflies and the nodes that fly them, and the page
# takes half a core or more (docs/browser.md "Benchmark"): it runs at a lower priority and,
# where there are two CPUs or more, on the last CPU only, as an operator's browser on another machine would,
# so that it never starves the simulated drones' physics loop and the links' watchdogs.
BROWSER_NICE = 10
# Chromium raises its GPU and compositor threads to nice -8 where it may (as root, or with CAP_SYS_NICE),
# which undid the lower priority above: measured, the GPU process's main thread ran at nice -8 and took a
# whole core. Without CAP_SYS_NICE (dropped from the bounding set before the driver starts, so neither it nor
# Chromium gets it back at exec) and with RLIMIT_NICE at 0, no process of the browser can raise its priority.
CAP_SYS_NICE = 23
PR_CAPBSET_DROP = 24


def _browser_priority():
    import ctypes
    import resource
    os.nice(BROWSER_NICE)
    resource.setrlimit(resource.RLIMIT_NICE, (0, 0))
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0)   # fails harmlessly without CAP_SETPCAP (not root)
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) > 1:
        os.sched_setaffinity(0, {cpus[-1]})


class LabPage:
    def __init__(self, profile_dir, compositing="software"):
        """``compositing``: "software" (the page composited on the CPU, the default) or "gpu" (Chromium's
        default, in the GPU process: SwiftShader on a machine without a GPU; for the benchmark's comparison)."""
        env = {**os.environ, "CHROMIUM": CHROMIUM, "LAB_PAGE_COMPOSITING": compositing}
        self.proc = subprocess.Popen([NODE, os.path.join(HERE, "lab_page_driver.mjs"), str(profile_dir)], cwd=HERE,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=env, preexec_fn=_browser_priority)

    def do(self, op, **kw):
        """Run one command; its value, or AssertionError with the driver's error and the page's console."""
        self.proc.stdin.write(json.dumps({"op": op, **kw}) + "\n")
        self.proc.stdin.flush()
        while True:
            line = self.proc.stdout.readline()
            if not line:
                raise AssertionError(f"the page driver exited: {self.proc.stderr.read()[-3000:]}")
            if line.startswith("{"):
                break
        out = json.loads(line)
        if not out["ok"]:
            raise AssertionError(f"{op} {kw}: {out['error']}\nconsole:\n" + "\n".join(out.get("console", [])))
        return out["value"]

    def text(self, testid):
        return self.do("eval", js=f"document.querySelector('[data-testid=\"{testid}\"]').textContent")

    def wait_text(self, testid, text, timeout_s=30):
        return self.do("wait", js=f"document.querySelector('[data-testid=\"{testid}\"]').textContent === "
                                  f"{json.dumps(text)}", timeout_s=timeout_s)

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"op": "quit"}) + "\n")
                self.proc.stdin.flush()
                self.proc.wait(20)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
