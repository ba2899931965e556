// The robot therapist (POMDP-IR), after Garcia, "Multimodal Human-Robot Interaction
// using Gestures and Speech Recognition" (IST Lisbon): a social robot coaches a patient
// through an active rehabilitation exercise, watches the movement (Kinect gesture
// classifier, OExer), talks with the patient (speech recognition, OFat), adapts its
// therapy style to the patient's personality and fatigue, and keeps an information
// reward on the patient's fatigue. One decision step is 5 seconds.
//
// From the paper: the variables, values and actions (Table I); the rewards of section
// IV.B.4 (encouragement +0.2 / +0.1 / -0.1, QueryPatient -0.2, None 0, EndTherapy -1
// when the patient is Energized and +0.1 otherwise); the information reward's threshold
// beta = 0.75 on Fat; the discount 0.9; Pers constant; Fat drifting toward Tired;
// P(Correct) rising after Nurture or Challenge; QueryPatient making a verbal answer
// much more likely; noisy gesture classification.
//
// Ours (the paper gives no number), each chosen for a behaviour the paper describes:
// - Reading of the encouragement reward ("rewarded 0.2 whenever the patient is
//   incorrectly performing the exercise or 0.1 when he/she shows signs of feeling
//   tired, and penalized -0.1 otherwise"): +0.2 for a faulty movement of an energized
//   patient, +0.1 for a faulty movement of a tired one, -0.1 when the movement is
//   correct. The readings that pay +0.1 (or more) for encouraging a tired patient
//   whatever the movement make encouragement always worth at least EndTherapy's +0.1,
//   so the robot would never end the therapy; the paper's robot ends it about 10 s
//   after it is sure the patient is tired and keeps failing.
// - Therapy style: -0.05 for the wrong style, 0 for the right one. Challenge is the
//   right style for an energized extrovert, Nurture for an introvert or a tired
//   patient ("the therapy style changes as a function of Fatigue and Personality";
//   Experiment A: the robot challenges the energetic extrovert, then nurtures once he
//   says he is weary). A bonus for the right style instead of a penalty would make
//   nurturing a tired, failing patient (+0.15) better than ending the therapy (+0.1).
// - Information reward on Fat: +0.25 for a right commit, -0.75 for a wrong one
//   (-0.75 / (0.25 + 0.75) = beta = 0.75). Small beside the domain rewards, so the
//   robot does not give up the task for it, large enough that a query (-0.2) pays
//   once neither commit does (the robot "queries while b(Tired) and b(Energized) are
//   both below 0.75").
// - Fat: Energized -> Tired with probability 0.08 per step, Tired stays Tired (the
//   exercise does not rest the patient): without an answer the belief on Energized
//   falls from 0.95 below 0.75 in 3 steps, so an energetic patient is queried every
//   3 to 4 steps (Experiment A: queries at steps 3, 7, ...).
// - Exer: an energized patient keeps a correct movement with 0.9 and corrects a faulty
//   one with 0.2 on his own, a tired one with 0.6 and 0.1; after Nurture or Challenge
//   the movement is correct with 0.9 (energized) or 0.5 (tired). Tired patients fail
//   more often, so faulty movements are (weak) evidence of fatigue, and the robot ends
//   the therapy when the patient is tired "and keeps failing".
// - OExer: Proper / Wrong is right with 0.93 for a correct movement and 0.9 for a
//   faulty one: after one Wrong b(Correct) is still about 0.3, after two b(Incorrect)
//   is about 0.95 (Experiment D), so the robot sometimes waits for a second Wrong.
// - OFat: unasked, an extrovert says how he feels now and then (0.3), an introvert
//   seldom (0.05); asked, an extrovert answers with 0.9, an introvert with 0.7; an
//   answer is right with 0.94. Without volunteered answers the belief on an
//   introvert's fatigue drifts, so introverts are queried more (Table II: "the number
//   of query actions is higher for the users classified as introverted"; Experiment
//   C: the robot queries until it gets an answer).
// - EndTherapy leaves the patient as he is: the model has no "session over" state, so
//   once ending is right the policy keeps choosing it; a run ends at the first
//   EndTherapy (the scenarios' `end` action).
// - Initial belief: Exer Correct 0.9, Fat Energized 0.95 (Experiment A: "at the
//   beginning the robot chooses not to act, since the exercise is well performed and
//   the agent has a low uncertainty regarding the fatigue"); Pers uniform in `init`,
//   and the two extra initial beliefs `adjunct initIntroverted` / `initExtroverted`
//   (Pers known, as the paper's designer knows it) are where the solver starts its
//   belief-sampling episodes. A scenario (spudd_models/therapist/) gives the robot the
//   patient's personality (`known`).
// - Solve with `--episode-length 15` (a therapy lasts about 15 steps): with the
//   default 50-step sampling episodes the 100 belief points come from a few long
//   episodes, and for some seeds the policy then misses the style (Challenge for an
//   energized extrovert); with 15-step episodes ten seeds out of ten get it right.

(variables
  (Exer Correct Incorrect)
  (Pers Introverted Extroverted)
  (Fat Tired Energized))
(observations
  (OExer Proper Wrong)
  (OFat Weary Energetic None))

init [* (Exer (Correct (0.9)) (Incorrect (0.1)))
        (Pers (Introverted (0.5)) (Extroverted (0.5)))
        (Fat (Tired (0.05)) (Energized (0.95)))]

// Fatigue drifts toward Tired, whatever the robot does.
dd fatigue
  (Fat (Tired (Fat' (Tired (1.0)) (Energized (0.0))))
       (Energized (Fat' (Tired (0.08)) (Energized (0.92)))))
enddd

// The movement without encouragement.
dd exercise
  (Fat (Tired (Exer (Correct (Exer' (Correct (0.6)) (Incorrect (0.4))))
                    (Incorrect (Exer' (Correct (0.1)) (Incorrect (0.9))))))
       (Energized (Exer (Correct (Exer' (Correct (0.9)) (Incorrect (0.1))))
                        (Incorrect (Exer' (Correct (0.2)) (Incorrect (0.8)))))))
enddd

// The movement after Nurture or Challenge.
dd encouraged
  (Fat (Tired (Exer' (Correct (0.5)) (Incorrect (0.5))))
       (Energized (Exer' (Correct (0.9)) (Incorrect (0.1)))))
enddd

// The gesture classifier.
dd gesture
  (Exer' (Correct (OExer' (Proper (0.93)) (Wrong (0.07))))
         (Incorrect (OExer' (Proper (0.1)) (Wrong (0.9)))))
enddd

// Unasked, an extrovert says how he feels now and then (0.3), an introvert seldom (0.05).
dd unasked
  (Pers (Introverted (Fat' (Tired (OFat' (Weary (0.047)) (Energetic (0.003)) (None (0.95))))
                           (Energized (OFat' (Weary (0.003)) (Energetic (0.047)) (None (0.95))))))
        (Extroverted (Fat' (Tired (OFat' (Weary (0.28)) (Energetic (0.02)) (None (0.7))))
                           (Energized (OFat' (Weary (0.02)) (Energetic (0.28)) (None (0.7)))))))
enddd

// Asked, an extrovert answers with 0.9, an introvert with 0.7; an answer is right with 0.94.
dd answer
  (Pers (Introverted (Fat' (Tired (OFat' (Weary (0.66)) (Energetic (0.04)) (None (0.3))))
                           (Energized (OFat' (Weary (0.04)) (Energetic (0.66)) (None (0.3))))))
        (Extroverted (Fat' (Tired (OFat' (Weary (0.85)) (Energetic (0.05)) (None (0.1))))
                           (Energized (OFat' (Weary (0.05)) (Energetic (0.85)) (None (0.1)))))))
enddd

// Encouragement: +0.2 for a faulty movement of an energized patient, +0.1 of a tired
// one, -0.1 for a correct movement (as a cost: the negation).
dd encouragement
  (Exer (Correct (0.1))
        (Incorrect (Fat (Tired (-0.1)) (Energized (-0.2)))))
enddd

action Nurture
  Exer (encouraged)
  Pers (SAMEPers)
  Fat (fatigue)
  observe
    OExer (gesture)
    OFat (unasked)
  endobserve
  // Nurture is the wrong style only for an energized extrovert.
  cost [+ (encouragement)
          (Pers (Introverted (0.0))
                (Extroverted (Fat (Tired (0.0)) (Energized (0.05)))))]
endaction

action Challenge
  Exer (encouraged)
  Pers (SAMEPers)
  Fat (fatigue)
  observe
    OExer (gesture)
    OFat (unasked)
  endobserve
  // Challenge is the right style only for an energized extrovert.
  cost [+ (encouragement)
          (Pers (Introverted (0.05))
                (Extroverted (Fat (Tired (0.05)) (Energized (0.0)))))]
endaction

action QueryPatient
  Exer (exercise)
  Pers (SAMEPers)
  Fat (fatigue)
  observe
    OExer (gesture)
    OFat (answer)
  endobserve
  cost (0.2)
endaction

action EndTherapy
  Exer (exercise)
  Pers (SAMEPers)
  Fat (fatigue)
  observe
    OExer (gesture)
    OFat (unasked)
  endobserve
  cost (Fat (Tired (-0.1)) (Energized (1.0)))
endaction

action None
  Exer (exercise)
  Pers (SAMEPers)
  Fat (fatigue)
  observe
    OExer (gesture)
    OFat (unasked)
  endobserve
  cost (0.0)
endaction

// The information reward on Fat (beta = 0.75): commit_k earns 0.25 when Fat = k and
// -0.75 otherwise; Null earns nothing.
IRaction AFat
  values (CommitTired CommitEnergized Null)
  cost (CommitTired     (Fat (Tired (-0.25)) (Energized (0.75)))
        CommitEnergized (Fat (Tired (0.75)) (Energized (-0.25)))
        Null            (0.0))
endaction

reward (0.0)
discount 0.9

// Extra initial beliefs: the patient's personality known (what a scenario's `known`
// gives the robot); the solver samples belief points from them too.
adjunct initIntroverted [* (Exer (Correct (0.9)) (Incorrect (0.1)))
                           (Pers (Introverted (1.0)) (Extroverted (0.0)))
                           (Fat (Tired (0.05)) (Energized (0.95)))]
adjunct initExtroverted [* (Exer (Correct (0.9)) (Incorrect (0.1)))
                           (Pers (Introverted (0.0)) (Extroverted (1.0)))
                           (Fat (Tired (0.05)) (Energized (0.95)))]
