"""The study run from a web page: `python -m dandelion.study run`'s protocol code (run_session: the seeded
order, the demonstration, the append-only participant logs, resume) driven over two topics instead of a
terminal. The page publishes commands on /dandelion/study/command (std_msgs/String, JSON):
  {"op": "start", "participant": "P01", "seed": 7 (optional), "demo": true (optional)}
  {"op": "answer", "text": "SF" | "r" | "q" | ""}      (what the terminal user would type)
and shows /dandelion/study/status (latched JSON): the participant, the current prompt, whether an answer
is awaited, trials answered, the last lines said. A page that reloads or reconnects gets the latched
status and carries on where the session is; a session stopped with "q" resumes on the next start with the
same participant (run_session reads the log). Params: ~out (directory of participant_<ID>.jsonl,
required), ~dry_run (no ROS presenter, nothing vibrates), ~config (haptics.yaml), ~sweeps."""
import json
import os
import queue
import threading

import rospy
from std_msgs.msg import String

from dandelion.ros import contract
from dandelion.study.cli import DEFAULT_HAPTICS
from dandelion.study.protocol import DryRunPresenter, StudyError, run_session

MAX_LINES = 30


class StudyWebNode:
    def __init__(self):
        self.out_dir = rospy.get_param("~out", "")
        if not self.out_dir:
            raise StudyError(f"{rospy.get_name()}: ~out: the directory of participant logs is required")
        os.makedirs(self.out_dir, exist_ok=True)
        self.dry_run = bool(rospy.get_param("~dry_run", False))
        self.config = rospy.get_param("~config", DEFAULT_HAPTICS)
        self.sweeps = int(rospy.get_param("~sweeps", 2))
        self.presenter = None
        self.answers = queue.Queue()
        self.lock = threading.Lock()
        self.thread = None
        self.status = {"participant": None, "running": False, "prompt": "", "waiting": False, "answered": 0,
                       "total": 0, "lines": [], "dry_run": self.dry_run}
        self.pub = rospy.Publisher(contract.STUDY_STATUS, String, queue_size=1, latch=True)
        self.sub = rospy.Subscriber(contract.STUDY_COMMAND, String, self.on_command, queue_size=50)
        self._publish()

    def _publish(self, **changes):
        with self.lock:
            self.status.update(changes)
            text = json.dumps(self.status)
        self.pub.publish(String(text))

    def say(self, line):
        with self.lock:
            self.status["lines"] = (self.status["lines"] + [str(line)])[-MAX_LINES:]
        self._publish()

    def ask(self, prompt):
        self._publish(prompt=prompt, waiting=True)
        while not rospy.is_shutdown():
            try:
                text = self.answers.get(timeout=0.5)
                break
            except queue.Empty:
                continue
        else:
            return None
        self._publish(waiting=False)
        return text

    def on_command(self, msg):
        try:
            cmd = json.loads(msg.data)
            op = cmd["op"]
        except (ValueError, TypeError, KeyError):
            rospy.logwarn(f"study_web: malformed command {msg.data[:200]!r} (expected JSON with an 'op')")
            return
        if op == "answer":
            if self.status["waiting"]:
                self.answers.put(str(cmd.get("text", "")))
            else:
                rospy.logwarn("study_web: an answer while no question is asked: ignored")
        elif op == "start":
            if self.thread is not None and self.thread.is_alive():
                self.say(f"a session for {self.status['participant']} is running; quit it first")
                return
            pid = str(cmd.get("participant", "")).strip()
            seed = cmd.get("seed")
            self.thread = threading.Thread(target=self._run, args=(pid, seed, bool(cmd.get("demo", True))),
                                           daemon=True)
            self.thread.start()
        else:
            rospy.logwarn(f"study_web: unknown op {op!r} (start, answer)")

    def _run(self, pid, seed, demo):
        while not self.answers.empty():
            self.answers.get_nowait()
        self._publish(participant=pid, running=True, prompt="", waiting=False, lines=[])
        try:
            if self.presenter is None:
                if self.dry_run:
                    self.presenter = DryRunPresenter(self.say)
                else:
                    from dandelion.haptics import load_config
                    from dandelion.ros.study_presenter import RosPresenter
                    self.presenter = RosPresenter(load_config(self.config), sweeps=self.sweeps, init_node=False)
            st = run_session(self.out_dir, pid, self.presenter, self.ask, self.say,
                             seed=None if seed in (None, "") else int(seed), demo=demo)
            self._publish(answered=len(st.answers), total=len(st.order))
        except (StudyError, ValueError) as exc:
            self.say(f"error: {exc}")
        finally:
            self._publish(running=False, waiting=False, prompt="")


def main():
    rospy.init_node("study_web")
    try:
        node = StudyWebNode()
    except StudyError as exc:
        rospy.logfatal(str(exc))
        raise SystemExit(2)
    rospy.loginfo(f"study_web: ready; participant logs in {node.out_dir}" + (" (dry run)" if node.dry_run else ""))
    print(f"study_web: ready; participant logs in {node.out_dir}", flush=True)
    rospy.spin()
