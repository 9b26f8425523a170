"""The numbers that define the game: time step, gravity, the bird's controller, the policy's chunks.

One module, imported by the environment that simulates them, the renderer that draws
them and the expert that plans with them.
"""

ACTION_CHUNK = 20  # target heights a policy plans per query
EXECUTE_STEPS = 10  # of which this many are executed before the policy is asked again
MAX_STEPS = 1000

# The environment's version, as its Gymnasium ids carry it (FlappyEnv's docstring keeps the history): raise it
# when an episode unfolds differently. The demonstrations' cache needs no bump: it fingerprints the code.
ENV_VERSION = 2

DT = 1.0 / 30.0
GRAVITY = 1.5  # course heights per second squared
KP = 30.0
KD = 9.0
MAX_THRUST = 2.0 * GRAVITY  # thrust acceleration is clipped to [0, MAX_THRUST]
SPEED = 0.3  # horizontal speed: 0.01 course units per step
BIRD_X0 = 0.0
BIRD_Y0 = 0.5
BIRD_RADIUS = 0.025
ACTION_TOLERANCE = 1e-6  # rounding slack on the [0, 1] action bound


# Problem 3's tilt setting (flappy.env_tilt): the bird must also keep itself level, and level is unstable.
TILT_ENV_VERSION = 1  # FlappyTiltEnv's own version, as its Gymnasium id carries it
TILT_LIMIT = 0.5  # radians: past this the bird has tipped over and the episode ends
TILT_INSTABILITY = 4.0  # 1/s²: the tilt's own acceleration is this times sin(tilt), away from level
TILT_TORQUE = 3.0  # rad/s²: the largest turning acceleration a torque command gives (action 0 or 1)
TILT_CLIMB_COUPLING = 0.3  # rad per course height: thrust above gravity pitches the bird back as it climbs
TILT_START_SPREAD = 0.05  # radians: each episode starts tilted by up to this much, drawn from its seed
TILT_RATE_SCALE = 2.0  # rad/s: the observed tilt rate spans [-this, this]
# The balancing expert's feedback: it cancels the tilt's own pull and brings it back to level like a
# critically damped spring (both poles at -4/s), a little faster than the tilt runs away (2/s).
TILT_EXPERT_KP = 16.0  # 1/s²
TILT_EXPERT_KD = 8.0  # 1/s
