"""The web app: tele-operate the agent (HumanNav), record demonstrations, watch agents."""
