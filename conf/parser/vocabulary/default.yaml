# Vocabulary of the command parsers (stages/command_parser.py), shared by parser=rules and parser=llm.
# Phrases are matched on lower-case word stems (giving = give, cups = cup) with punctuation dropped;
# "*" stands for up to `max_gap_words` other words ("pick * up" matches "pick the cup up").
# The longest match wins, and the words it uses are not matched again ("plastic coffee cup" is a
# plastic cup, not a paper one).
max_gap_words: 4

# The task's objects (conf/object/<name>.yaml) and the phrases that name them.
objects:
  paper_cup: [paper cup, paper * cup, coffee cup, cardboard cup, paperboard cup, paper mug, to go cup, takeaway cup]
  plastic_cup: [plastic cup, plastic * cup, disposable cup, pet cup, polystyrene cup, party cup, solo cup]
  glass_goblet: [wine glass, wineglass, goblet, stemmed glass, stem glass, glass goblet, champagne glass, glass]
# Phrases naming several objects: a clear "which one?" error instead of a guess.
ambiguous:
  cup: [paper_cup, plastic_cup]
  mug: [paper_cup, plastic_cup]

# Actions (conf/action/<name>.yaml). A command naming several takes the first in `action_priority`.
actions:
  hand_over: [hand, hand * over, give, pass, bring * me, bring * to me, bring * here, bring * over,
              take * to me, fetch * for me, get me, get * for me, deliver * to me, hand off]
  pick_and_place: [put, place, move, set * down, put * down, transfer, relocate, reposition,
                   drop * off, take * to, bring * to, carry * to, move * to, place * on, put * on]
  pick_up: [pick, pick * up, lift, grab, grasp, take, hold, get, raise, fetch, collect, grip, seize]
action_priority: [hand_over, pick_and_place, pick_up]   # most specific first (DESIGN §4)
default_action: pick_up        # when the command names no action ("the wine glass, gently")

# Interaction modes (conf/mode/<name>.yaml); a command with none gets `default_mode`.
modes:
  gently: [gently, gentle, carefully, careful, softly, delicately, delicate, lightly, tenderly,
           cautiously, with care, light grip, light touch]   # not "soft": "soft plastic cup"
  firmly: [firmly, firm, tightly, tight, securely, secure, strongly, forcefully, solidly,
           firm grip, strong grip]   # not "hard": "hard plastic cup"
default_mode: default
# A mode phrase after one of these in the same clause is not counted: "don't squeeze the cup
# too tightly" does not ask for firmly. A clause ends at , ; : . ! ? or a dash, or before one of
# `clause_words` ("don't spill it and hold it firmly" still asks for firmly).
negations: [not, dont, never, without]   # apostrophes are dropped: "don't" -> dont
clause_words: [and, but, then, so]
