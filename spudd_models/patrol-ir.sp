// A small POMDP-IR model (Spaan, Veiga & Lima 2015): a camera watches one of three
// rooms; a person moves between them. The information action `report` commits to
// a belief about the person's room and is rewarded when right. Written for sperseus.

(variables
  (cam r1 r2 r3)
  (person r1 r2 r3))
(observations (seen yes no))

init [* (cam (r1 (1.0)) (r2 (0.0)) (r3 (0.0)))
        (person (r1 (0.3333333333333333)) (r2 (0.3333333333333333)) (r3 (0.3333333333333334)))]

dd personMoves
  (person (r1 (person' (r1 (0.8)) (r2 (0.2)) (r3 (0.0))))
          (r2 (person' (r1 (0.1)) (r2 (0.8)) (r3 (0.1))))
          (r3 (person' (r1 (0.0)) (r2 (0.2)) (r3 (0.8)))))
enddd

dd detector
  [+ [* (cam' (r1 (person' (r1 (1.0)) (r2 (0.0)) (r3 (0.0))))
              (r2 (person' (r1 (0.0)) (r2 (1.0)) (r3 (0.0))))
              (r3 (person' (r1 (0.0)) (r2 (0.0)) (r3 (1.0)))))
        (seen' (yes (0.9)) (no (0.1)))]
     [* [+ (1.0) [* (-1.0) (cam' (r1 (person' (r1 (1.0)) (r2 (0.0)) (r3 (0.0))))
                                 (r2 (person' (r1 (0.0)) (r2 (1.0)) (r3 (0.0))))
                                 (r3 (person' (r1 (0.0)) (r2 (0.0)) (r3 (1.0)))))]]
        (seen' (yes (0.05)) (no (0.95)))]]
enddd

action watch1
  cam (cam' (r1 (1.0)))
  person (personMoves)
  observe seen (detector) endobserve
endaction

action watch2
  cam (cam' (r2 (1.0)))
  person (personMoves)
  observe seen (detector) endobserve
endaction

action watch3
  cam (cam' (r3 (1.0)))
  person (personMoves)
  observe seen (detector) endobserve
endaction

IRaction report
  values (r1 r2 r3 none)
  cost (r1   (person (r1 (-1.0)) (r2 (0.5)) (r3 (0.5)))
        r2   (person (r1 (0.5)) (r2 (-1.0)) (r3 (0.5)))
        r3   (person (r1 (0.5)) (r2 (0.5)) (r3 (-1.0)))
        none (0.0))
endaction

reward (0.0)
discount 0.95
tolerance 0.001
