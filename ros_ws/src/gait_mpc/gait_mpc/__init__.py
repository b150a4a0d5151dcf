"""End-point nonlinear MPC (CasADi) standing in for the central nervous system, and its node.

``settings``: ``MpcSettings`` (weights, bounds, horizon, solver; flat dotted parameters);
``ocp``: the parametric NLP (inverse-dynamics multiple shooting) built once;
``endpoint_mpc``: ``EndpointMpc.solve(t_s, x, plan) -> SolveResult``; ``targets``: end-of-step
targets from the plans; ``closed_loop``: ``simulate`` (ROS-free loop with the plant);
``mpc_node``: ``MpcNode`` on ``gait_contract.node_api``; ``tuning``: measurements on trials.
Import the submodules (they load CasADi); this package module stays light.
"""
