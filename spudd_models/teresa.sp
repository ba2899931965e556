// TERESA: a telepresence robot keeps a socially correct distance and bearing to
// the person it talks with, although person detection is noisy. An event-driven
// POMDP with action constraints, after R. Pronk's MSc thesis "Decision-Making
// under Uncertainty for Social Robots" (University of Amsterdam; the TERESA
// project), solved by constraint-compliant Perseus (CC-Perseus). Written for
// sperseus (issue 16); `examples/teresa.rs` compares its policy with plain
// Perseus and a reactive controller, and the README's section "The TERESA
// robot" shows the table.
//
// Events. Every decision step is an *event* (the thesis's semi-asynchronous
// execution): the robot acts when its detection of the target changes. The
// transition T(s'|s,a) is the state at the next event, and the observation
// O(o|s,s',a) is what that event's detection shows:
// - a state change that is detected: the new bearing (and distance) is seen;
// - a state change that is missed: the false-negative symbol `fn` (o_f). It is
//   `unobservable`: a running controller never receives it, and the action is
//   held (C(a, o_f) = {a}, thesis eq. 15), so a turn goes on through a missed
//   event; CC-Perseus plans knowing it;
// - a detection without a state change (s' = s): a false positive. Half of
//   them are a person behind the robot (`behindL` / `behindR`: the thesis's old
//   controller turned away from the conversation toward such a person); the
//   other half are the bearing estimate jumping one bin.
// Events come from processes running at rates (per unit of time); the next
// event is the first of them, so P(event) = its rate / the sum of the rates of
// the events that can happen from s (a move off the end of the range cannot).
// The CPTs below are those ratios, written with `[# var' ...]` over the rates.
// At most one variable changes per event: `bearing` is unchanged when `dist`
// changed (a synchronic arc on dist').
//
// From the thesis (section 2.2, its state space, and 2.1, 2.3.2, 2.4.2, 3.1.1):
// - dist {personal social public}: the three K-means clusters of the approach
//   distances, centres 0.71 m, 1.16 m, 1.68 m (the thesis's d_personal,
//   d_social, d_public);
// - bearing: 10-degree bins from -50 to +50 degrees, 11 states; `l` = positive
//   bearing = the target to the robot's left (thesis eq. 2 in robot axes, x
//   forward, y left), `r` = negative. 3 x 11 = 33 states, 18 distinct costs;
// - the social cost is symmetric in the bearing, lowest at the social (normal)
//   distance and zero bearing, highest at the public (far) distance; the state
//   cost combines the two as their average (section 2.1 suggests it);
// - the observation function O(o|s,s',a), the false-negative symbol o_f, the
//   hold constraint C(a, o) and CC-Perseus; the uniform initial belief.
// Not modelled: the closer "normal" distance with background noise (0.75 m, a
// hearing problem), groups (the bearing to a group's centre).
//
// Ours (the thesis gives no number; each is there for a behaviour):
// - bearing cost 0, 0.1, 0.25, 0.45, 0.7, 1 at 0..50 degrees: rises with
//   |bearing| (thesis Fig. 13b), 1 at 50 degrees, which also stands for "50 or
//   beyond, the screen not viewable" (the thesis: beside or behind the robot the
//   cost should not differ much). A separate out-of-view state would make the
//   back-projections' dense tables (13 x 13 bearings x 3 x 3 distances x 14
//   detections) exceed the engine's limit of 16384 entries: an earlier version
//   of this model with it took 82 s to solve, against 11 s with 11 bins;
// - distance cost personal 0.6, social 0, public 1 (the order of the pilots'
//   negative feedback, thesis Fig. 8b);
// - moveCost 0.02 per event of a turn or a drive: without it the policy wiggles
//   around the target at no cost (the thesis's pilots disliked sudden turns and
//   random distance changes, section 2.3.1);
// - rates: rotation 1 bin per unit of time while turning; translation 0.6 bins
//   (the robot turns faster than it drives); the person drifts 0.05 per bearing
//   direction and 0.03 per distance direction; false positives 0.1 (so while the
//   robot stands still, 38% of its events are false positives);
// - missed changes: missStay 0.1 standing still, missMove 0.2 driving,
//   missTurn 0.7 while turning: the people tracker loses most 10-degree steps
//   while the robot rotates. This is the number that makes the hold matter: a
//   turn toward the target goes on past it when the arrival is missed (thesis
//   3.1.1: the agent may move through states unseen, and cannot change its
//   action on an event it does not perceive). With 0.5, CC-Perseus and the
//   unconstrained policy had the same social cost within noise; with 0.7
//   CC-Perseus turns only when the target is well off and stops early, and its
//   social cost is clearly lower (README, "The TERESA robot");
// - detection noise: a perceived change shows the new bearing with 0.9, each
//   neighbouring bin with 0.05 (beyond +-50: behind), the new distance with 0.9
//   (0.95 at the ends), a neighbour with 0.05;
// - discount 0.95 per event;
// - the `after` rule: right after the target is detected in the personal zone,
//   the robot may not drive forward (proxemics, thesis 2.2: "you are invading
//   my personal space"). It is the one constraint a running controller can
//   violate (the hold follows only o_f, which it never receives), so `run`
//   refuses `act forward` there.

(variables
  (dist personal social public)
  (bearing r50 r40 r30 r20 r10 ahead l10 l20 l30 l40 l50))
// ob: the detected bearing (behind the robot beyond +-50), or `fn`: a change
// the detection missed. od: the detected distance (`fn` with ob = fn).
(observations
  (ob behindR r50 r40 r30 r20 r10 ahead l10 l20 l30 l40 l50 behindL fn)
  (od personal social public fn))

// Rates (events per unit of time).
dd rotation (1.0) enddd
dd translation (0.6) enddd
dd driftB (0.05) enddd
dd driftD (0.03) enddd
dd fpRate (0.1) enddd
// Probability that a change is missed (o_f), by what the robot is doing.
dd missStay (0.1) enddd
dd missTurn (0.7) enddd
dd missMove (0.2) enddd
// Cost of an event spent turning or driving.
dd moveCost (0.02) enddd

// 1 where the target is one distance further (dUp) or closer (dDown) at dist'
dd dUp (dist (personal (dist' (social (1)))) (social (dist' (public (1)))) (public (0))) enddd
dd dDown (dist (personal (0)) (social (dist' (personal (1)))) (public (dist' (social (1))))) enddd
// 1 where the target appears one bin further right (b' = b - 10 degrees)
dd binRight
  (bearing
    (r50 (0))
    (r40 (bearing' (r50 (1))))
    (r30 (bearing' (r40 (1))))
    (r20 (bearing' (r30 (1))))
    (r10 (bearing' (r20 (1))))
    (ahead (bearing' (r10 (1))))
    (l10 (bearing' (ahead (1))))
    (l20 (bearing' (l10 (1))))
    (l30 (bearing' (l20 (1))))
    (l40 (bearing' (l30 (1))))
    (l50 (bearing' (l40 (1))))
  )
enddd
// 1 where the target appears one bin further left (b' = b + 10 degrees)
dd binLeft
  (bearing
    (r50 (bearing' (r40 (1))))
    (r40 (bearing' (r30 (1))))
    (r30 (bearing' (r20 (1))))
    (r20 (bearing' (r10 (1))))
    (r10 (bearing' (ahead (1))))
    (ahead (bearing' (l10 (1))))
    (l10 (bearing' (l20 (1))))
    (l20 (bearing' (l30 (1))))
    (l30 (bearing' (l40 (1))))
    (l40 (bearing' (l50 (1))))
    (l50 (0))
  )
enddd
// 1 where there is a bin further right (a move to the right can happen)
dd roomRight
  (bearing (r50 (0)) (r40 (1)) (r30 (1)) (r20 (1)) (r10 (1)) (ahead (1)) (l10 (1)) (l20 (1)) (l30 (1)) (l40 (1)) (l50 (1)))
enddd
// 1 where there is a bin further left
dd roomLeft
  (bearing (r50 (1)) (r40 (1)) (r30 (1)) (r20 (1)) (r10 (1)) (ahead (1)) (l10 (1)) (l20 (1)) (l30 (1)) (l40 (1)) (l50 (0)))
enddd
// A perceived change: the new bearing is detected, or a neighbouring bin (at +-50: behind)
dd detBearing
  (bearing'
    (r50 (ob' (behindR (0.05)) (r50 (0.9)) (r40 (0.05))))
    (r40 (ob' (r50 (0.05)) (r40 (0.9)) (r30 (0.05))))
    (r30 (ob' (r40 (0.05)) (r30 (0.9)) (r20 (0.05))))
    (r20 (ob' (r30 (0.05)) (r20 (0.9)) (r10 (0.05))))
    (r10 (ob' (r20 (0.05)) (r10 (0.9)) (ahead (0.05))))
    (ahead (ob' (r10 (0.05)) (ahead (0.9)) (l10 (0.05))))
    (l10 (ob' (ahead (0.05)) (l10 (0.9)) (l20 (0.05))))
    (l20 (ob' (l10 (0.05)) (l20 (0.9)) (l30 (0.05))))
    (l30 (ob' (l20 (0.05)) (l30 (0.9)) (l40 (0.05))))
    (l40 (ob' (l30 (0.05)) (l40 (0.9)) (l50 (0.05))))
    (l50 (ob' (l40 (0.05)) (l50 (0.9)) (behindL (0.05))))
  )
enddd
// A false positive (no change): a person behind the robot, or the estimate jumping a bin
dd fpBearing
  (bearing
    (r50 (ob' (behindR (0.25)) (r40 (0.5)) (behindL (0.25))))
    (r40 (ob' (behindR (0.25)) (r50 (0.25)) (r30 (0.25)) (behindL (0.25))))
    (r30 (ob' (behindR (0.25)) (r40 (0.25)) (r20 (0.25)) (behindL (0.25))))
    (r20 (ob' (behindR (0.25)) (r30 (0.25)) (r10 (0.25)) (behindL (0.25))))
    (r10 (ob' (behindR (0.25)) (r20 (0.25)) (ahead (0.25)) (behindL (0.25))))
    (ahead (ob' (behindR (0.25)) (r10 (0.25)) (l10 (0.25)) (behindL (0.25))))
    (l10 (ob' (behindR (0.25)) (ahead (0.25)) (l20 (0.25)) (behindL (0.25))))
    (l20 (ob' (behindR (0.25)) (l10 (0.25)) (l30 (0.25)) (behindL (0.25))))
    (l30 (ob' (behindR (0.25)) (l20 (0.25)) (l40 (0.25)) (behindL (0.25))))
    (l40 (ob' (behindR (0.25)) (l30 (0.25)) (l50 (0.25)) (behindL (0.25))))
    (l50 (ob' (behindR (0.25)) (l40 (0.5)) (behindL (0.25))))
  )
enddd

// The detected distance of a perceived event (odSensor: `fn` when ob = fn).
dd detDist
  (dist' (personal (od' (personal (0.95)) (social (0.05))))
         (social (od' (personal (0.05)) (social (0.9)) (public (0.05))))
         (public (od' (social (0.05)) (public (0.95)))))
enddd
dd odSensor [+ [* (obfn) (odfn)] [* [- (1) (obfn)] (detDist)]] enddd

// unchanged: 1 on a false positive (the event changed nothing); changed: 1 on
// a real change; distMoved: 1 where the distance changed.
dd unchanged [* (SAMEdist) (SAMEbearing)] enddd
dd changed [- (1) (unchanged)] enddd
dd distMoved [- (1) (SAMEdist)] enddd
// The detected bearing: a change is missed (fn) or seen; a false positive
// shows a person behind or a jump of one bin.
dd obStay [+ [* (changed) [+ [* (missStay) (obfn)] [* [- (1) (missStay)] (detBearing)]]] [* (unchanged) (fpBearing)]] enddd
dd obTurn [+ [* (changed) [+ [* (missTurn) (obfn)] [* [- (1) (missTurn)] (detBearing)]]] [* (unchanged) (fpBearing)]] enddd
dd obMove [+ [* (changed) [+ [* (missMove) (obfn)] [* [- (1) (missMove)] (detBearing)]]] [* (unchanged) (fpBearing)]] enddd

// Rates of the bearing's moves (b, b') and their total (b); of the
// distance's moves (d, d'). turnLeft (counterclockwise) makes the target
// appear further right.
dd bDrift [* (driftB) [+ (binRight) (binLeft)]] enddd
dd bDriftTotal [* (driftB) [+ (roomRight) (roomLeft)]] enddd
dd bLeft [+ [* (rotation) (binRight)] (bDrift)] enddd
dd bLeftTotal [+ [* (rotation) (roomRight)] (bDriftTotal)] enddd
dd bRight [+ [* (rotation) (binLeft)] (bDrift)] enddd
dd bRightTotal [+ [* (rotation) (roomLeft)] (bDriftTotal)] enddd
dd dDrift [* (driftD) [+ (dUp) (dDown)]] enddd
dd dForward [+ [* (translation) (dDown)] (dDrift)] enddd
dd dBackward [+ [* (translation) (dUp)] (dDrift)] enddd

// Per action: dist' from the rates of every event (a distance move, or a
// bearing move or false positive at d' = d); bearing' given dist' (unchanged
// when the distance moved, else the bearing moves and false positives).
action stay
  dist [# dist' [+ (dDrift) [* (SAMEdist) [+ (bDriftTotal) (fpRate)]]]]
  bearing [# bearing' [+ [* (distMoved) (SAMEbearing)] [* (SAMEdist) [+ (bDrift) [* (fpRate) (SAMEbearing)]]]]]
  observe ob (obStay) od (odSensor) endobserve
endaction
action turnLeft
  dist [# dist' [+ (dDrift) [* (SAMEdist) [+ (bLeftTotal) (fpRate)]]]]
  bearing [# bearing' [+ [* (distMoved) (SAMEbearing)] [* (SAMEdist) [+ (bLeft) [* (fpRate) (SAMEbearing)]]]]]
  observe ob (obTurn) od (odSensor) endobserve
  cost (moveCost)
endaction
action turnRight
  dist [# dist' [+ (dDrift) [* (SAMEdist) [+ (bRightTotal) (fpRate)]]]]
  bearing [# bearing' [+ [* (distMoved) (SAMEbearing)] [* (SAMEdist) [+ (bRight) [* (fpRate) (SAMEbearing)]]]]]
  observe ob (obTurn) od (odSensor) endobserve
  cost (moveCost)
endaction
action forward
  dist [# dist' [+ (dForward) [* (SAMEdist) [+ (bDriftTotal) (fpRate)]]]]
  bearing [# bearing' [+ [* (distMoved) (SAMEbearing)] [* (SAMEdist) [+ (bDrift) [* (fpRate) (SAMEbearing)]]]]]
  observe ob (obMove) od (odSensor) endobserve
  cost (moveCost)
endaction
action backward
  dist [# dist' [+ (dBackward) [* (SAMEdist) [+ (bDriftTotal) (fpRate)]]]]
  bearing [# bearing' [+ [* (distMoved) (SAMEbearing)] [* (SAMEdist) [+ (bDrift) [* (fpRate) (SAMEbearing)]]]]]
  observe ob (obMove) od (odSensor) endobserve
  cost (moveCost)
endaction

// The social cost (the average of the two costs); the reward is its negative.
// The adjunct keeps it for the comparison's measurements.
dd distanceCost (dist (personal (0.6)) (social (0)) (public (1))) enddd
dd bearingCost
  (bearing (r50 (1)) (r40 (0.7)) (r30 (0.45)) (r20 (0.25)) (r10 (0.1))
           (ahead (0))
           (l10 (0.1)) (l20 (0.25)) (l30 (0.45)) (l40 (0.7)) (l50 (1)))
enddd
dd socialCost [* (0.5) [+ (distanceCost) (bearingCost)]] enddd
reward [* (-1) (socialCost)]
adjunct socialCost (socialCost)
discount 0.95

// C(a, o): o_f is never received, and the action is held after it (thesis
// eq. 15); no forward drive right after a detection in the personal zone.
constraints
  unobservable (ob fn)
  hold (ob fn)
  after * (od personal) (ob behindR r50 r40 r30 r20 r10 ahead l10 l20 l30 l40 l50 behindL) allow (stay turnLeft turnRight backward)
endconstraints
