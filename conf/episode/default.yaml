# How an episode runs, for training and evaluation alike (reference: "Timing and control").
policy_rate_hz: 10       # the policy decides at 10 Hz; the QP runs at the env's controller rate
max_policy_steps: 300    # at most 300 policy steps per episode (then truncation)
hold_reward: last        # a policy step's reward over its control steps: last (the last one's, with the
                         # earlier ones' constraint penalties) or sum (HoldCommand, docs/transforms.md)
