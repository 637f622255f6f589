# rl-baselines3-zoo hyperparameters (its own YAML format) for every uvs_gym ID: SAC with the
# recipe of the shipped models (agents/baselines/README.md, "Reproduce"; agents/sb3/config.py
# DEFAULTS): rl-zoo's FetchReach settings, 128-128 networks, the goal error inside the network
# (agents.sb3.features.GoalErrorExtractor, VecNormalize on 'observation' only), and the
# training env of agents.sb3.make_env (agents.sb3.zoo.ZooEnv: the study's conditions drawn per
# episode, a loss of the features as a time-out, the action on [-1, 1] bent by action_power on
# action_scale of the bounds, 4 past actions and their encoder, feature and goal changes).
# HerReplayBuffer on the position and alignment IDs only: on a trajectory it would relabel a
# moving goal as a fixed one. docs/training.md has the command.
#
#   python -m rl_zoo3.train --algo sac --env uvs_gym/PA10ShapeAlign-v0 --gym-packages uvs_gym \
#       --conf-file agents.sb3.zoo --num-threads 1 --seed 0
#
# --env-kwargs replaces env_kwargs below as a whole (rl-zoo does not merge them): repeat
# terminate_on_success:False and max_episode_steps there.

.sac: &sac
  policy: MultiInputPolicy
  batch_size: 256
  gamma: 0.95
  learning_rate: 0.001
  learning_starts: 1000
  ent_coef: auto
  tau: 0.005
  # eval'd by rl-zoo in rl_zoo3.exp_manager, where get_class_by_name is imported
  policy_kwargs: "dict(net_arch=[128, 128], features_extractor_class=get_class_by_name('agents.sb3.features.GoalErrorExtractor'))"
  normalize: "{'norm_obs': True, 'norm_reward': False, 'norm_obs_keys': ['observation']}"
  callback: agents.sb3.zoo.ZooMeta  # saves what agents.SB3Agent needs with the model

# the position and alignment IDs: hold the goal to the end of the episode, with HER; the
# episode lengths the shipped models were trained on (above learning_starts, so HER has a whole
# episode to relabel before the first update)
.her: &her
  <<: *sac
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4)"

uvs_gym/PA10ShapeAlign-v0:
  <<: *her
  n_timesteps: 200000
  buffer_size: 200000
  env_kwargs: {terminate_on_success: false, max_episode_steps: 300}
  env_wrapper:
    - agents.sb3.zoo.ZooEnv:
        {action_scale: 0.2, action_power: 3, history: 4, history_changes: true, conditions: {}}

uvs_gym/PA10ShapeAlign6D-v0:
  <<: *her
  n_timesteps: 200000
  buffer_size: 200000
  env_kwargs: {terminate_on_success: false, max_episode_steps: 600}
  env_wrapper:
    - agents.sb3.zoo.ZooEnv:
        {action_scale: 0.2, action_power: 3, history: 4, history_changes: true, conditions: {}}

uvs_gym/MicroPosition-v0:
  <<: *her
  n_timesteps: 150000
  buffer_size: 150000
  env_kwargs: {terminate_on_success: false, max_episode_steps: 200}
  env_wrapper:
    - agents.sb3.zoo.ZooEnv:
        {action_scale: 0.3, action_power: 2, history: 4, history_changes: true, conditions: {}}

# the trajectory IDs: plain SAC; an episode is one lap
uvs_gym/PA10Trajectory-v0:
  <<: *sac
  n_timesteps: 150000
  buffer_size: 150000
  env_wrapper:
    - agents.sb3.zoo.ZooEnv:
        {action_scale: 0.5, action_power: 1, history: 4, history_changes: true, conditions: {}}

uvs_gym/MicroTrajectory-v0:
  <<: *sac
  n_timesteps: 150000
  buffer_size: 150000
  env_wrapper:
    - agents.sb3.zoo.ZooEnv:
        action_scale: 0.6
        action_power: 2
        history: 4
        history_changes: true
        conditions: {n_p: [0.4, 3.0]}  # up to 3 px per frame: the tip stays in view
