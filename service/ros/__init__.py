"""The service's side of ROS: the links to rosbridge and the machines behind them."""
