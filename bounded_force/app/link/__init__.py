"""The robot link (issue 30, docs/link.md): the controller and the simulated robot in their own
processes, speaking Drake's lcmt_* messages over a loopback transport."""
