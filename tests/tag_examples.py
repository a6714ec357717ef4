"""Example tag sets of every task (Table 4.1 of the thesis) and example captions, shared by the tests.

Import the constants (`from tag_examples import PICK`: tests/ is on the path through tests/conftest.py);
the `example_tags` fixture of tests/conftest.py gives them by task.
"""

PICK = {
    "task": "pick",
    "action": "pick",
    "agent": "left robot",
    "color": "red",
    "object": "mug",
    "direction": "front",
}
EXCHANGE = {
    "task": "exchange",
    "action": "exchange",
    "agent1": "left robot",
    "agent2": "right robot",
    "color": "blue",
    "object": "mug",
}
TWIST = {"task": "twist", "action": "twist", "agent": "right robot", "object": "jar lid"}
OPEN = {
    "task": "open",
    "action": "open",
    "agent": "left robot",
    "object": "saucepan lid",
    "direction": "right",
}
# The thesis' own Pour example.
POUR_THESIS = {
    "task": "pour",
    "action": "pour",
    "agent": "right robot",
    "color1": "blue",
    "object1": "bottle",
    "color2": "gray",
    "object2": "small circular bowl",
    "direction": "top right",
    "quantity": "partially",
}
POUR = {
    "task": "pour",
    "action": "pour",
    "agent": "left robot",
    "color1": "red",
    "object1": "mug",
    "color2": "orange",
    "object2": "small circular bowl",
    "direction": "left",
    "quantity": "partially",
}
BY_TASK = {"pick": PICK, "exchange": EXCHANGE, "twist": TWIST, "open": OPEN, "pour": POUR}

# Four captions of four tasks: the model tests' vocabulary and targets.
CAPTIONS = [
    "the left robot took the red mug from the front of the table",
    "the blue mug was handed to the right robot",
    "a jar lid was turned by the right robot",
    "the green bottle was partially poured by the left robot into the small gray circular bowl at the back",
]
# Tags of the four captions (the role heads' targets in a grounded batch).
CAPTION_TAGS = [
    {"task": "pick", "action": "pick", "agent": "left robot", "color": "red", "object": "mug",
     "direction": "front"},
    {"task": "exchange", "action": "exchange", "agent1": "left robot", "agent2": "right robot",
     "color": "blue", "object": "mug"},
    {"task": "twist", "action": "twist", "agent": "right robot", "object": "jar lid"},
    {"task": "pour", "action": "pour", "agent": "left robot", "color1": "green", "object1": "bottle",
     "color2": "gray", "object2": "small circular bowl", "direction": "back", "quantity": "partially"},
]  # fmt: skip
