"""Self-play on the UAV confrontation: the team view, frozen opponents, snapshots and the league."""
