"""h-MADDPG replication: UAV swarm confrontation simulator, learners and the staged pipeline."""
