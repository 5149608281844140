"""The participant's screen: a third-person view of the simulation and a heads-up display.

``view.py`` places the participant's camera (the protocol's ``[viewer]``); ``mirror.py`` copies the visual
shapes and poses of a PyBullet client into another one; ``hud.py`` draws the heads-up display on a pygame
surface; ``window.py`` is the window's own process (pygame, EGL rendering of the mirrored scene);
``screen.py`` is the session's handle on that process, and the live display the trial loop feeds.
"""
