"""The four-drone cflib Swarm script (examples/swarm_leds_go_to.py) against four software Crazyflies:
LEDs through led.bitmask, takeoff, a square of relative go_to, land; the sim's truth is sampled while
it flies. No assertion on wall-clock speed."""
import importlib.util
import os
import threading

import numpy as np


HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "..", "examples", "swarm_leds_go_to.py")


def load_script():
    spec = importlib.util.spec_from_file_location("swarm_leds_go_to", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_four_drone_swarm_script_with_leds_and_relative_go_to(sim, tmp_path):
    sim = sim(4, initial_positions=[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    mod = load_script()
    start = sim.truth().position.copy()
    done, error = threading.Event(), []

    def run():
        try:
            mod.run(sim.uris, height_m=0.5, side_m=0.3, leg_s=1.5, cache_dir=str(tmp_path))
        except Exception as exc:          # reported below
            error.append(exc)
        finally:
            done.set()
    threading.Thread(target=run, daemon=True).start()
    seen_leds = [set() for _ in range(4)]
    path = []
    while not done.wait(0.05):
        path.append(sim.truth().position.copy())
        for k in range(4):
            leds = sim.firmware(k + 1).leds
            if leds:
                seen_leds[k].add(tuple(sorted(n for n, on in leds.items() if on)))
    assert not error, error
    path = np.array(path)
    for k in range(4):
        assert seen_leds[k] == {(("blue_l", "green_l", "red_l", "green_r")[k],)}, seen_leds[k]
        rel = path[:, k] - start[k]
        assert rel[:, 2].max() > 0.45, "took off"
        # The relative square: +x, then +y, back: the drone reached both far corners.
        assert rel[:, 0].max() > 0.27 and rel[:, 1].max() > 0.27
        assert np.linalg.norm(sim.truth().position[k][:2] - start[k][:2]) < 0.05, "landed where it started"
        assert not sim.truth().motors_on[k]
        assert sim.firmware(k + 1).leds is None, "LEDs handed back to the sequencer"
