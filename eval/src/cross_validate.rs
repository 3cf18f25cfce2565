//! Leave-one-body-out cross-validation: every setting of the improved method that was chosen by
//! looking at data (which ingredient is on) is chosen on the other bodies, and the held-out body
//! is scored with the choice. The held-out figures are what to expect on a person the method has
//! never seen; the choice on every body is what ships.

use mimic_reconstruct::improved::{Evidence, Ingredients, StraightArmDepth, STRAIGHT_BLEND_DEG};
use std::collections::BTreeSet;
use std::fmt::Write;
use std::str::FromStr;

use crate::ablation::AblationSetup;
use crate::evaluate::{evaluate, ArmOutcome, Observation, Reference, Run};
use crate::manifest::ManifestRecord;
use crate::metrics::{round3, MaeAccumulator, JOINTS};
use crate::variant::ImprovedVariant;

/// What a fold leaves out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CrossValidateBy {
    /// One body (the manifest's `body`) at a time.
    Body,
}

impl FromStr for CrossValidateBy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "body" => Ok(Self::Body),
            _ => Err(format!("unknown cross-validation unit {s:?} (expected body)")),
        }
    }
}

impl CrossValidateBy {
    pub fn plural(self) -> &'static str {
        match self {
            Self::Body => "bodies",
        }
    }
}

impl std::fmt::Display for CrossValidateBy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Body => "body",
        })
    }
}

/// The settings a fold chooses among: the shipped method first (it wins ties), then each
/// data-chosen ingredient switched the other way.
pub fn candidates() -> Vec<(String, Ingredients)> {
    let all = Ingredients::default();
    let mut v = vec![("improved (shipped)".to_string(), all)];
    type Switch = fn(&mut Ingredients) -> &mut bool;
    let toggles: [(&str, Switch); 13] = [
        ("lifted depth", |i| &mut i.lift_depth),
        ("shoulder pitch's own lift", |i| &mut i.pitch_bilateral_lift),
        ("torso yaw from the world landmarks", |i| &mut i.world_torso_yaw),
        ("hand depth from hand 3D", |i| &mut i.hand_world_depth),
        ("pose hand points' world depth", |i| &mut i.pose_hand_world_depth),
        ("hand chirality check", |i| &mut i.hand_chirality),
        ("frontal band", |i| &mut i.frontal_band),
        ("continuous forearm reference", |i| &mut i.continuous_reference),
        ("elbow-uncertainty band", |i| &mut i.elbow_uncertainty_band),
        ("elbow noise-bias correction", |i| &mut i.elbow_noise_debias),
        ("neutral wrist without a hand", |i| &mut i.neutral_unobserved_wrist),
        ("anatomical depth signs", |i| &mut i.anatomical_signs),
        ("generic viewpoint in the depth signs", |i| &mut i.generic_view_signs),
    ];
    for (name, field) in toggles {
        let mut i = all;
        let on = field(&mut i);
        *on = !*on;
        let sign = if *on { '+' } else { '-' };
        v.push((format!("improved {sign} {name}"), i));
    }
    // Straight-arm depth for both limbs is not a candidate: it lowers the mean but raises the
    // wrist's error on the dev set and the dev sequence (eval/RESULTS.md).
    v.push((
        "improved, straight-arm depth off".to_string(),
        Ingredients { straight_arm_depth: StraightArmDepth::Off, ..all },
    ));
    v.push((
        "improved, straight-arm depth below 10 degrees of image bend".to_string(),
        Ingredients { straight_arm_max_image_bend_deg: STRAIGHT_BLEND_DEG.0, ..all },
    ));
    // The lift's two uncertainties, each a step either way.
    let e = all.evidence;
    for (name, evidence) in [
        ("length sigma", Evidence { length_rel_sigma: 0.5 * e.length_rel_sigma, ..e }),
        ("length sigma", Evidence { length_rel_sigma: 1.5 * e.length_rel_sigma, ..e }),
        ("world-angle sigma", Evidence { world_angle_sigma_rad: 0.75 * e.world_angle_sigma_rad, ..e }),
        ("world-angle sigma", Evidence { world_angle_sigma_rad: 1.5 * e.world_angle_sigma_rad, ..e }),
    ] {
        let value = if name == "length sigma" { evidence.length_rel_sigma } else { evidence.world_angle_sigma_rad };
        v.push((format!("improved, {name} {value:.3}"), Ingredients { evidence, ..all }));
    }
    v
}

/// One fold: the held-out group, the candidate chosen on the others, its held-out errors.
#[derive(Debug, Clone)]
pub struct Fold {
    pub held_out: String,
    pub chosen: usize,
    pub held_out_mae: MaeAccumulator,
    /// The chosen candidate's mean on the training groups.
    pub training_mean_deg: f64,
}

/// The cross-validation's result.
#[derive(Debug, Clone)]
pub struct CrossValidation {
    pub by: CrossValidateBy,
    pub candidate_names: Vec<String>,
    pub folds: Vec<Fold>,
    /// Every candidate's outcomes on every record (manifest order).
    outcomes: Vec<Vec<ArmOutcome>>,
    /// The candidate chosen on every group (what the data would ship).
    pub chosen_on_all: usize,
}

fn mae(outcomes: &[&ArmOutcome]) -> MaeAccumulator {
    let mut m = MaeAccumulator::default();
    for o in outcomes.iter().filter(|o| o.detected()) {
        m.add_all(&o.errors_deg(Reference::Truth, Run::WithHands));
    }
    m
}

/// The index of the candidate with the lowest mean over `keep`'s arms among those with no joint
/// worse than candidate 0's (the shipped method; the rule that no joint gets worse), the
/// earlier on a tie within 1e-9 degree, and that mean.
fn choose(outcomes: &[Vec<ArmOutcome>], keep: impl Fn(&ArmOutcome) -> bool) -> (usize, f64) {
    let maes: Vec<MaeAccumulator> =
        outcomes.iter().map(|o| mae(&o.iter().filter(|a| keep(a)).collect::<Vec<_>>())).collect();
    let joint = |m: &MaeAccumulator, k: usize| m.mae_deg(k).unwrap_or(f64::INFINITY);
    let mut best = (0, maes[0].mean_of_joints_deg().unwrap_or(f64::INFINITY));
    for (k, m) in maes.iter().enumerate().skip(1) {
        let admissible = (0..JOINTS.len()).all(|j| joint(m, j) <= joint(&maes[0], j) + 1e-9);
        let mean = m.mean_of_joints_deg().unwrap_or(f64::INFINITY);
        if admissible && mean < best.1 - 1e-9 {
            best = (k, mean);
        }
    }
    best
}

/// Runs every candidate under `setup` on every record once, then leaves each group out in turn.
/// `observations[i]` is `manifest[i]`'s.
pub fn run(
    manifest: &[ManifestRecord],
    observations: &[Observation],
    candidates: &[(String, Ingredients)],
    setup: &AblationSetup,
    by: CrossValidateBy,
) -> CrossValidation {
    let outcomes: Vec<Vec<ArmOutcome>> = candidates
        .iter()
        .map(|(_, ing)| {
            let method = ImprovedVariant {
                opts: setup.opts,
                ingredients: Ingredients { focal_px: setup.focal_px, ..*ing },
                calibration_by_body: setup.calibration_by_body.clone(),
                manifest_focal: setup.manifest_focal,
            };
            evaluate(manifest, observations, &method)
        })
        .collect();
    CrossValidation::from_outcomes(candidates.iter().map(|(n, _)| n.clone()).collect(), outcomes, by)
}

impl CrossValidation {
    /// The folds over every candidate's outcomes on the same records (`outcomes[k]`: candidate
    /// `k`'s, in the same order for every candidate; candidate 0 wins ties).
    pub fn from_outcomes(candidate_names: Vec<String>, outcomes: Vec<Vec<ArmOutcome>>, by: CrossValidateBy) -> Self {
        let group = |o: &ArmOutcome| match by {
            CrossValidateBy::Body => o.body.clone(),
        };
        let groups: BTreeSet<String> = outcomes.first().map(|o| o.iter().map(group).collect()).unwrap_or_default();
        let folds = groups
            .iter()
            .map(|held_out| {
                let (chosen, training_mean_deg) = choose(&outcomes, |o| &group(o) != held_out);
                let held: Vec<&ArmOutcome> = outcomes[chosen].iter().filter(|o| &group(o) == held_out).collect();
                Fold { held_out: held_out.clone(), chosen, held_out_mae: mae(&held), training_mean_deg }
            })
            .collect();
        let (chosen_on_all, _) = choose(&outcomes, |_| true);
        Self { by, candidate_names, folds, outcomes, chosen_on_all }
    }
}

impl CrossValidation {
    /// Every arm as its fold's choice predicts it (manifest order): the held-out predictions.
    pub fn held_out_outcomes(&self) -> Vec<ArmOutcome> {
        let chosen_for = |g: &str| self.folds.iter().find(|f| f.held_out == g).map(|f| f.chosen).unwrap_or(0);
        (0..self.outcomes[0].len())
            .map(|i| {
                let body = &self.outcomes[0][i].body;
                self.outcomes[chosen_for(body)][i].clone()
            })
            .collect()
    }

    /// The held-out errors pooled over every fold.
    pub fn pooled_mae(&self) -> MaeAccumulator {
        mae(&self.held_out_outcomes().iter().collect::<Vec<_>>())
    }

    /// The first candidate (the shipped method) on every arm, without selection.
    pub fn shipped_mae(&self) -> MaeAccumulator {
        mae(&self.outcomes[0].iter().collect::<Vec<_>>())
    }

    pub fn method_name(&self) -> String {
        format!(
            "improved, each {} held out, its settings chosen on the other {} ({} candidates)",
            self.by,
            self.folds.len().saturating_sub(1),
            self.candidate_names.len()
        )
    }

    /// The table: one row per held-out group (the candidate chosen on the others), the pooled
    /// held-out row, the shipped method without selection, and the choice on every group.
    pub fn markdown(&self) -> String {
        let mut s = format!("| held-out {} | chosen on the others |", self.by);
        for j in JOINTS {
            let _ = write!(s, " {} |", j.name());
        }
        s.push_str(" mean |\n|---|---|");
        for _ in 0..=JOINTS.len() {
            s.push_str("---:|");
        }
        s.push('\n');
        let cells = |m: &MaeAccumulator| {
            let c = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into());
            let mut t = String::new();
            for k in 0..JOINTS.len() {
                let _ = write!(t, " {} |", c(m.mae_deg(k)));
            }
            let _ = write!(t, " {} |", c(m.mean_of_joints_deg()));
            t
        };
        for f in &self.folds {
            let _ = writeln!(s, "| {} | {} |{}", f.held_out, self.candidate_names[f.chosen], cells(&f.held_out_mae));
        }
        let _ = writeln!(s, "| **all, held out** | |{}", cells(&self.pooled_mae()));
        let _ = writeln!(s, "| all, {} without selection | |{}", self.candidate_names[0], cells(&self.shipped_mae()));
        let _ = writeln!(
            s,
            "\nChosen on all {} {} together: {}{}.",
            self.folds.len(),
            self.by.plural(),
            self.candidate_names[self.chosen_on_all],
            if self.chosen_on_all == 0 { " (what ships)" } else { " (not what ships)" }
        );
        s
    }

    pub fn json(&self) -> String {
        let fold = |f: &Fold| {
            serde_json::json!({
                "held_out": f.held_out,
                "chosen": self.candidate_names[f.chosen],
                "training_mean_mae_vs_truth_deg": round3(f.training_mean_deg),
                "held_out_mae_vs_truth_deg": f.held_out_mae.to_map(),
                "held_out_mean_mae_vs_truth_deg": f.held_out_mae.mean_of_joints_deg().map(round3),
            })
        };
        let pooled = self.pooled_mae();
        let shipped = self.shipped_mae();
        let v = serde_json::json!({
            "by": self.by.to_string(),
            "candidates": self.candidate_names,
            "folds": self.folds.iter().map(fold).collect::<Vec<_>>(),
            "held_out_mae_vs_truth_deg": pooled.to_map(),
            "held_out_mean_mae_vs_truth_deg": pooled.mean_of_joints_deg().map(round3),
            "shipped_mae_vs_truth_deg": shipped.to_map(),
            "shipped_mean_mae_vs_truth_deg": shipped.mean_of_joints_deg().map(round3),
            "chosen_on_all": self.candidate_names[self.chosen_on_all],
        });
        serde_json::to_string_pretty(&v).expect("JSON values always serialise")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::Arm;

    /// One arm of `body` whose five errors are all `error_deg` (truth 0, prediction the error).
    fn arm(body: &str, error_deg: f64) -> ArmOutcome {
        arm_joints(body, [error_deg; 5])
    }

    /// One arm of `body` with these five errors.
    fn arm_joints(body: &str, errors_deg: [f64; 5]) -> ArmOutcome {
        ArmOutcome {
            image: format!("{body}.jpg"),
            body: body.into(),
            pose: "1".into(),
            view: "0".into(),
            arm: Arm::Left,
            miss_reason: None,
            hand_used: true,
            predicted_deg: errors_deg.map(Some),
            pose_only_deg: errors_deg.map(Some),
            truth_deg: [Some(0.0); 5],
            table_deg: None,
        }
    }

    /// Candidate `a` is better on bodies x and y, `b` on z by far (so `b` wins on all three
    /// together): each fold chooses on the other two, so z's held-out error is `a`'s, not the
    /// `b` that a choice including z would give it.
    #[test]
    fn each_fold_chooses_on_the_other_groups_and_scores_the_held_out_one() {
        let a = vec![arm("x", 1.0), arm("y", 1.0), arm("z", 10.0)];
        let b = vec![arm("x", 2.0), arm("y", 2.0), arm("z", 0.0)];
        let cv = CrossValidation::from_outcomes(vec!["a".into(), "b".into()], vec![a, b], CrossValidateBy::Body);
        let chosen: Vec<(&str, usize)> = cv.folds.iter().map(|f| (f.held_out.as_str(), f.chosen)).collect();
        // Without x: a 5.5 vs b 1.0 -> b; without y: the same; without z: a 1 vs b 2 -> a.
        assert_eq!(chosen, [("x", 1), ("y", 1), ("z", 0)]);
        let held: Vec<f64> = cv.folds.iter().map(|f| f.held_out_mae.mean_of_joints_deg().unwrap()).collect();
        assert_eq!(held, [2.0, 2.0, 10.0]);
        assert!((cv.pooled_mae().mean_of_joints_deg().unwrap() - 14.0 / 3.0).abs() < 1e-12);
        // On everything b wins (1.33 vs 4): what would ship.
        assert_eq!(cv.chosen_on_all, 1);
        assert!((cv.shipped_mae().mean_of_joints_deg().unwrap() - 4.0).abs() < 1e-12);
        let table = cv.markdown();
        assert!(table.contains("| z | a |") && table.contains("(not what ships)"), "{table}");
        // A tie keeps the first candidate.
        let same = vec![arm("x", 1.0), arm("y", 1.0)];
        let cv = CrossValidation::from_outcomes(
            vec!["a".into(), "b".into()],
            vec![same.clone(), same],
            CrossValidateBy::Body,
        );
        assert!(cv.folds.iter().all(|f| f.chosen == 0) && cv.chosen_on_all == 0);
        // A candidate with a lower mean that makes one joint worse is never chosen.
        let shipped = vec![arm_joints("x", [5.0; 5]), arm_joints("y", [5.0; 5])];
        let trade = vec![arm_joints("x", [1.0, 1.0, 1.0, 1.0, 6.0]), arm_joints("y", [1.0, 1.0, 1.0, 1.0, 6.0])];
        let cv =
            CrossValidation::from_outcomes(vec!["a".into(), "b".into()], vec![shipped, trade], CrossValidateBy::Body);
        assert!(cv.folds.iter().all(|f| f.chosen == 0) && cv.chosen_on_all == 0);
    }
}
