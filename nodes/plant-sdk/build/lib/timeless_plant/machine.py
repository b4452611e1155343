"""The plant's state machine, event by event (no I/O): the duties of docs/plant-contract.md,
for any `Plant` (the author's simulator) and its `Task`."""

from . import wire


class Attempt:
    def __init__(self, episode, attempt, started_at):
        self.episode, self.attempt = episode, attempt
        self.t = 0.0
        self.started_at = started_at
        self.due = None  # sim time: [(index, sample_at, deliver_at)]
        self.next = 0
        self.cmds = []
        self.applied = 0
        self.next_tick = started_at
        self.done = False


class PlantMachine:
    """Events in (`handle_*`), messages out (`self.out`: (topic, message) pairs)."""

    def __init__(self, plant, clock, seed, state_rate, robot=None):
        self.clock = clock  # "SimTime" or "WallClock"
        self.seed = seed
        self.robot = robot  # a fleet's robot id, declared in the spec; None: the one robot
        self.sim = plant
        self.task = plant.task
        self.horizon = self.task.horizon
        self.state_period = 1.0 / state_rate
        self.current = None  # (episode, attempt)
        self.version = None
        self.run = None
        self.early_schedule = None
        self.references = None  # (zero_cost, reference_cost)
        self.evaluated = {}
        self.evaluating = set()
        self.rejected = 0
        self.shutdown = False
        self.seq = 0
        self.out = []

    def reject(self, what):
        self.rejected += 1
        if self.rejected <= 10:
            print(f"rejected {what}", flush=True)

    def header(self, t):
        self.seq += 1
        return wire.header(self.seq, t)

    def spec(self):
        return self.task.spec(self.header(0.0), self.clock, self.robot)

    def state_msg(self, index):
        run = self.run
        return {
            "header": self.header(run.t),
            "episode": run.episode,
            "attempt": run.attempt,
            "index": index,
            "t": float(run.t),
            "x": self.sim.state(),
            "u": self.sim.control(),
            "xdot": self.sim.derivative(),
        }

    # Episode events -------------------------------------------------------------------------

    def handle_episode(self, now, episode, attempt, kind, version):
        if kind == "Shutdown":
            if self.current and episode in (self.current[0], self.current[0] + 1):
                self.shutdown = True
            else:
                self.reject(f"Shutdown of foreign episode {episode}")
            return
        if kind != "Start":
            return
        if self.current == (episode, attempt):
            return  # a re-send
        if self.current and episode not in (self.current[0], self.current[0] + 1):
            return self.reject(f"Start of foreign episode {episode}")
        self.current, self.version = (episode, attempt), version
        self.sim.reset(self.task.episode_x0(self.seed, episode, self.robot))
        self.run = Attempt(episode, attempt, now)
        early, self.early_schedule = self.early_schedule, None
        if early and early[:2] == (episode, attempt):
            self.handle_schedule(*early)

    def handle_schedule(self, episode, attempt, due):
        if self.clock != "SimTime":
            return self.reject("schedule: the plant runs on the wall clock")
        run = self.run
        if run is None:
            self.early_schedule = (episode, attempt, due)
            return
        if (run.episode, run.attempt) != (episode, attempt):
            if self.current and episode in (self.current[0], self.current[0] + 1):
                self.early_schedule = (episode, attempt, due)
            else:
                self.reject(f"schedule of foreign episode {episode}")
            return
        if run.due is not None:
            return  # a re-send
        if due and due[-1][2] > self.horizon:
            return self.reject("schedule delivers after T")
        run.due = due
        run.cmds = [None] * len(due)
        self.advance_lockstep()

    # Commands -------------------------------------------------------------------------------

    def handle_command(self, now, episode, attempt, obs_seq, u):
        if len(u) != self.task.m:
            return self.reject(f"command with {len(u)} entries, m = {self.task.m}")
        run = self.run
        if run is None or self.current != (episode, attempt):
            return self.reject(f"command of episode {episode} attempt {attempt}")
        if self.clock == "SimTime":
            slot = None
            if run.due is not None and obs_seq is not None:
                slot = next((j for j in range(run.next) if run.due[j][0] == obs_seq), None)
            if slot is None:
                return self.reject(f"command: no sample {obs_seq} is waiting")
            if run.cmds[slot] is None:
                run.cmds[slot] = u
                self.advance_lockstep()
        else:
            if run.done:
                return
            t = min(now - run.started_at, self.horizon)
            self.sim.advance(t - run.t)
            run.t = max(run.t, t)
            self.sim.set_control(u)

    def advance_lockstep(self):
        """Sim time: publishes every sample whose commands are in, then the final state at T."""
        run = self.run
        while run is not None and run.due is not None and not run.done:
            due = run.due
            target = due[run.next][1] if run.next < len(due) else self.horizon
            # Every command delivered before the target must be in.
            while run.applied < run.next and due[run.applied][2] <= target:
                u = run.cmds[run.applied]
                if u is None:
                    return
                at = due[run.applied][2]
                self.sim.advance(at - run.t)
                run.t = max(run.t, at)
                self.sim.set_control(u)
                run.applied += 1
            if run.next == len(due) and run.applied < run.next:
                return  # the last commands hold after T: wait for them, then end
            self.sim.advance(target - run.t)
            run.t = max(run.t, target)
            if run.next < len(due):
                index = due[run.next][0]
                run.next += 1
                self.out.append(("state", self.state_msg(index)))
            else:
                run.done = True
                self.out.append(("state", self.state_msg(None)))

    def tick(self, now):
        """Wall clock: the state at the state rate until T."""
        run = self.run
        if self.clock != "WallClock" or run is None or run.done or now < run.next_tick:
            return
        t = min(now - run.started_at, self.horizon)
        self.sim.advance(t - run.t)
        run.t = max(run.t, t)
        period = self.state_period
        run.next_tick = run.next_tick + period if run.next_tick + period > now else now + period
        run.done = t >= self.horizon
        self.out.append(("state", self.state_msg(None)))

    def deadline(self):
        run = self.run
        if self.clock == "WallClock" and run is not None and not run.done:
            return run.next_tick
        return None

    # Evaluation -----------------------------------------------------------------------------

    def handle_policy(self, version, payload):
        """Returns a job for the evaluator process, or None."""
        if self.version is not None and version not in (self.version, self.version + 1):
            return self.reject(f"policy version {version} is not this run's")
        if version in self.evaluated:
            return self.publish_eval(version)
        if version in self.evaluating:
            return None
        self.evaluating.add(version)
        return ("evaluate", version, payload)

    def references_job(self):
        return ("references",)

    def handle_evaluated(self, version, result):
        self.evaluating.discard(version)
        self.evaluated[version] = result
        while len(self.evaluated) > 64:
            del self.evaluated[min(self.evaluated)]
        self.publish_eval(version)

    def handle_references(self, refs):
        self.references = refs
        for v in sorted(self.evaluated):
            self.publish_eval(v)

    def publish_eval(self, version):
        if self.references is None or version not in self.evaluated:
            return None
        cost, worst = self.evaluated[version]
        zero, reference = self.references
        self.out.append(
            (
                "eval",
                {
                    "header": self.header(0.0),
                    "episode": max(version - 1, 0),
                    "policy_version": version,
                    "eval_cost": float(cost),
                    "optimum": None,
                    "static_optimum": None,
                    "zero_cost": float(zero),
                    "reference_cost": float(reference),
                    "max_deviation": worst,
                    "method": "",
                },
            )
        )
        return None
