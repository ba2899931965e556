#!/usr/bin/env python3
"""A robot's decision loop on a sperseus policy: the Tiger problem, step by step.

The robot stands before two doors; a tiger is behind one of them. It can
listen (its ears are right 85% of the time, cost 1) or open a door (+10 for
the treasure, -100 for the tiger; the tiger then hides again at random). This
script plays the world in Python (as a ROS node would read its sensors), and
asks a `sperseus.Controller` what to do after every observation:

    pip install ./python            # once: builds and installs the package
    python examples/robot_loop.py --steps 20 --seed 3
    python examples/robot_loop.py --policy tiger.policy   # a policy `sperseus solve` wrote

Without --policy the model is solved first (Ctrl-C stops the solve and keeps
the best policy so far).
"""

import argparse
import random
import sys
from pathlib import Path

import sperseus

HERE = Path(__file__).resolve().parent
MODEL = HERE.parent / "spudd_models" / "tiger.sp"
EARS = 0.85  # P(hear the tiger's side | listen), as in tiger.sp


def reward(action: str, tiger: str) -> float:
    """The model's reward of an action with the tiger behind `tiger`."""
    if action == "listen":
        return -1.0
    opened = "left" if action == "openLeft" else "right"
    return -100.0 if opened == tiger else 10.0


def sense(action: str, tiger: str, rng: random.Random) -> str:
    """What the robot hears after `action` (listening is informative, opening is not)."""
    if action == "listen":
        side = tiger if rng.random() < EARS else ("right" if tiger == "left" else "left")
    else:
        side = rng.choice(["left", "right"])
    return "hearLeft" if side == "left" else "hearRight"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(MODEL), help="the Tiger model (default: spudd_models/tiger.sp)")
    ap.add_argument("--policy", help="a policy file solved for the model (default: solve now)")
    ap.add_argument("--steps", type=int, default=15, help="decisions to make")
    ap.add_argument("--seed", type=int, default=1, help="seed of the simulated world")
    args = ap.parse_args()

    model = sperseus.load(args.model)
    if args.policy:
        policy = sperseus.load_policy(args.policy)
    else:
        policy = sperseus.solve(
            model, time_limit=30,
            progress=lambda it, v, s: print(f"\rsolving: iteration {it}, V(b0) {v:.4f}, {s:.1f}s", end="", flush=True),
        )
        print(f"\n{policy}")

    rng = random.Random(args.seed)
    tiger = rng.choice(["left", "right"])
    robot = sperseus.Controller(model, policy)
    decision = robot.reset()
    total = 0.0
    print(f"{'step':>4}  {'P(tiger left)':>13}  {'action':<10} {'value':>8}  heard      reward")
    for step in range(args.steps):
        p_left = float(robot.belief()["tiger"][0])
        action = decision.action          # carry it out ...
        r = reward(action, tiger)
        heard = sense(action, tiger, rng)  # ... and read the sensor
        total += r
        print(f"{step:>4}  {p_left:>13.3f}  {action:<10} {decision.value:>8.3f}  {heard:<10} {r:+.0f}")
        if action != "listen":
            tiger = rng.choice(["left", "right"])  # the tiger hides again
        following = robot.observe({"growl": heard})
        if following is None:                      # a finite horizon ended
            break
        decision = following
    print(f"total reward {total:+.0f} in {step + 1} steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
