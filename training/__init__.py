"""Learning: independent dueling-DQN trainers over many seeds and agents."""
