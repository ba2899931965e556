//! Unit tests of the format module: every error kind (rendered messages as insta snapshots), lexing edge
//! cases and the SPUDD constructs.

use super::lexer::{lex, Interner, TokenKind};
use super::*;

const BASE: &str = "\
(variables (huc yes no) (l office shop))
(observations (o a b))
action go
    huc (huc (yes (1.0 0.0)) (no (0.0 1.0)))
    l (l (office (0.1 0.9)) (shop (0.9 0.1)))
    observe o (0.5 0.5) endobserve
endaction
reward (huc (yes (1.0)) (no (0.0)))
discount 0.9
";

fn ok(text: &str) -> ModelAst {
    match parse_str("test.dat", text.as_bytes()) {
        Ok(m) => m,
        Err(e) => panic!("unexpected error:\n{}", e.render()),
    }
}

fn err(text: &str, kind: ErrorKind) -> String {
    match parse_str("test.dat", text.as_bytes()) {
        Ok(_) => panic!("expected an error of kind {kind:?}"),
        Err(e) => {
            assert_eq!(e.kind, kind, "wrong kind:\n{}", e.render());
            assert_eq!(e.severity, Severity::Error);
            assert!(e.line >= 1 && e.column >= 1);
            assert_eq!(e.to_string(), e.render());
            e.render()
        }
    }
}

/// BASE with one substitution (which must apply).
fn base_with(from: &str, to: &str) -> String {
    assert!(BASE.contains(from), "{from}");
    BASE.replacen(from, to, 1)
}

#[test]
fn base_parses() {
    let m = ok(BASE);
    assert_eq!(m.state_vars.len(), 2);
    assert_eq!(m.obs_vars[0].values, vec!["a", "b"]);
    assert_eq!(m.actions.len(), 1);
    assert_eq!(m.actions[0].cpts.len(), 2);
    assert_eq!(m.actions[0].observe.len(), 1);
    assert_eq!(m.discount, 0.9);
    assert!(m.warnings.is_empty());
    assert!(m.spudd_dialect);
}

// ---------------------------------------------------------------- rendering

#[test]
fn render_shape() {
    let text = "(variables (huc yes no))\naction a\n    huc (hux (yes (1.0)) (no (0.0)))\nendaction\ndiscount 0.9\n";
    let e = parse_str("coffee.dat", text.as_bytes()).unwrap_err();
    assert_eq!(
        e.render(),
        "error: unknown variable `hux`\n --> coffee.dat:3:10\n  |\n3 |     huc (hux (yes (1.0)) (no (0.0)))\n  |          ^^^ expected a declared state or observation variable"
    );
    assert_eq!((e.line, e.column), (3, 10));
    assert_eq!(&*e.source_line, "    huc (hux (yes (1.0)) (no (0.0)))");
    assert!(std::mem::size_of::<Diagnostic>() <= 128);
}

#[test]
fn render_two_digit_line_and_tabs() {
    let mut text = String::from("(variables (huc yes no))\n");
    for _ in 0..10 {
        text.push_str("// comment\n");
    }
    text.push_str("action a\n\thuc\t(hux (yes (1.0)))\nendaction\ndiscount 0.9\n");
    insta::assert_snapshot!(
        "render_two_digit_line_and_tabs",
        err(&text, ErrorKind::UnknownVariable)
    );
}

#[test]
fn columns_count_characters() {
    let text = "// é ü\n(variables (a x y)) é";
    let e = parse_str("t", text.as_bytes()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::InvalidCharacter);
    assert_eq!((e.line, e.column), (2, 21));
}

// ---------------------------------------------------------------- error kinds

#[test]
fn e_unknown_keyword() {
    insta::assert_snapshot!(
        "unknown_keyword",
        err(
            &base_with("discount 0.9", "discount 0.9\nobsdd x (1.0)"),
            ErrorKind::UnknownKeyword
        )
    );
}

#[test]
fn e_unknown_variable() {
    insta::assert_snapshot!(
        "unknown_variable",
        err(
            &base_with("reward (huc", "reward (hux"),
            ErrorKind::UnknownVariable
        )
    );
}

#[test]
fn e_unknown_cpt_variable() {
    insta::assert_snapshot!(
        "unknown_cpt_variable",
        err(
            &base_with("    l (l (office", "    q (l (office"),
            ErrorKind::UnknownVariable
        )
    );
}

#[test]
fn e_observation_var_as_cpt() {
    insta::assert_snapshot!(
        "observation_var_as_cpt",
        err(
            &base_with("    l (l (office", "    o (l (office"),
            ErrorKind::UnknownVariable
        )
    );
}

#[test]
fn e_unknown_value() {
    insta::assert_snapshot!(
        "unknown_value",
        err(
            &base_with("(no (0.0)))\ndiscount", "(maybe (0.0)))\ndiscount"),
            ErrorKind::UnknownValue
        )
    );
}

#[test]
fn e_wrong_variable_value() {
    insta::assert_snapshot!(
        "wrong_variable_value",
        err(
            &base_with("reward (huc (yes (1.0))", "reward (huc (office (1.0))"),
            ErrorKind::WrongVariableValue
        )
    );
}

#[test]
fn e_unknown_dd() {
    insta::assert_snapshot!(
        "unknown_dd",
        err(
            &base_with("reward (huc (yes (1.0))", "reward (huc (yes (bonus))"),
            ErrorKind::UnknownDd
        )
    );
}

#[test]
fn e_variable_used_as_dd() {
    insta::assert_snapshot!(
        "variable_used_as_dd",
        err(
            &base_with("reward (huc (yes (1.0))", "reward (huc (yes (l))"),
            ErrorKind::UnknownDd
        )
    );
}

#[test]
fn e_dd_defined_later() {
    let text = base_with("reward (huc (yes (1.0))", "reward (huc (yes (later))")
        + "dd later (1.0) enddd\n";
    err(&text, ErrorKind::UnknownDd);
}

#[test]
fn e_duplicate_variable() {
    insta::assert_snapshot!(
        "duplicate_variable",
        err(
            &base_with("(l office shop)", "(l office shop) (huc a b)"),
            ErrorKind::DuplicateVariable
        )
    );
}

#[test]
fn e_duplicate_variable_state_obs() {
    err(
        &base_with("(o a b)", "(o a b) (l p q)"),
        ErrorKind::DuplicateVariable,
    );
}

#[test]
fn e_duplicate_value() {
    insta::assert_snapshot!(
        "duplicate_value",
        err(
            &base_with("(l office shop)", "(l office shop office)"),
            ErrorKind::DuplicateValue
        )
    );
}

#[test]
fn e_duplicate_action() {
    let text = base_with(
        "reward",
        "action go\n huc (SAMEhuc) l (SAMEl) observe o (0.5 0.5) endobserve\nendaction\nreward",
    );
    insta::assert_snapshot!("duplicate_action", err(&text, ErrorKind::DuplicateAction));
}

#[test]
fn e_duplicate_dd() {
    let text = base_with("action go", "dd x (1.0) enddd\ndd x (2.0) enddd\naction go");
    insta::assert_snapshot!("duplicate_dd", err(&text, ErrorKind::DuplicateDd));
}

#[test]
fn e_duplicate_child() {
    insta::assert_snapshot!(
        "duplicate_child",
        err(
            &base_with("(no (0.0)))\ndiscount", "(yes (0.0)))\ndiscount"),
            ErrorKind::DuplicateChild
        )
    );
}

#[test]
fn e_duplicate_definition() {
    insta::assert_snapshot!(
        "duplicate_reward",
        err(
            &base_with("discount 0.9", "reward (0.0)\ndiscount 0.9"),
            ErrorKind::DuplicateDefinition
        )
    );
    insta::assert_snapshot!(
        "duplicate_cpt",
        err(
            &base_with("    observe", "    huc (SAMEhuc)\n    observe"),
            ErrorKind::DuplicateDefinition
        )
    );
}

#[test]
fn e_name_starts_with_digit() {
    insta::assert_snapshot!(
        "name_starts_with_digit",
        err(
            &base_with("(l office shop)", "(2l office shop)"),
            ErrorKind::NameStartsWithDigit
        )
    );
    insta::assert_snapshot!(
        "name_starts_with_digit_node",
        err(
            &base_with("reward (huc (yes", "reward (2huc (yes"),
            ErrorKind::NameStartsWithDigit
        )
    );
    err(
        &base_with("action go", "action 9go"),
        ErrorKind::NameStartsWithDigit,
    );
}

#[test]
fn e_too_few_values() {
    insta::assert_snapshot!(
        "too_few_values",
        err(&base_with("(o a b)", "(o a)"), ErrorKind::TooFewValues)
    );
}

#[test]
fn e_missing_cpt() {
    insta::assert_snapshot!(
        "missing_cpt",
        err(
            &base_with("    l (l (office (0.1 0.9)) (shop (0.9 0.1)))\n", ""),
            ErrorKind::MissingCpt
        )
    );
}

#[test]
fn e_missing_observe_block() {
    insta::assert_snapshot!(
        "missing_observe_block",
        err(
            &base_with("    observe o (0.5 0.5) endobserve\n", ""),
            ErrorKind::MissingObservation
        )
    );
}

#[test]
fn e_missing_observation_function() {
    let text = base_with("(o a b)", "(o a b) (o2 x y)");
    insta::assert_snapshot!(
        "missing_observation_function",
        err(&text, ErrorKind::MissingObservation)
    );
}

#[test]
fn e_missing_ir_cost() {
    let text = base_with(
        "reward",
        "IRaction look values (p q) cost (p (1.0)) endaction\nreward",
    );
    insta::assert_snapshot!("missing_ir_cost", err(&text, ErrorKind::MissingIrCost));
}

#[test]
fn e_missing_variables() {
    insta::assert_snapshot!(
        "missing_variables",
        err("discount 0.9\n", ErrorKind::MissingVariables)
    );
}

#[test]
fn e_no_actions() {
    insta::assert_snapshot!(
        "no_actions",
        err("(variables (a x y))\ndiscount 0.9\n", ErrorKind::NoActions)
    );
}

#[test]
fn e_missing_discount() {
    insta::assert_snapshot!(
        "missing_discount",
        err(
            &base_with("discount 0.9\n", "tolerance 0.1\n"),
            ErrorKind::MissingDiscount
        )
    );
}

#[test]
fn e_discount_one_without_horizon() {
    insta::assert_snapshot!(
        "discount_one_without_horizon",
        err(
            &base_with("discount 0.9", "discount 1.0"),
            ErrorKind::DiscountOneWithoutHorizon
        )
    );
    let m = ok(&base_with("discount 0.9", "discount 1.0\nhorizon 40"));
    assert_eq!((m.discount, m.horizon), (1.0, Some(40)));
}

#[test]
fn e_discount_out_of_range() {
    insta::assert_snapshot!(
        "discount_out_of_range",
        err(
            &base_with("discount 0.9", "discount 1.5"),
            ErrorKind::DiscountOutOfRange
        )
    );
    err(
        &base_with("discount 0.9", "discount 0"),
        ErrorKind::DiscountOutOfRange,
    );
    err(
        &base_with("discount 0.9", "discount -0.5"),
        ErrorKind::DiscountOutOfRange,
    );
}

#[test]
fn e_non_constant_discount() {
    insta::assert_snapshot!(
        "non_constant_discount",
        err(
            &base_with("discount 0.9", "discount [* (0.9) (0.9)]"),
            ErrorKind::NonConstantDiscount
        )
    );
}

#[test]
fn e_reward_on_observation() {
    insta::assert_snapshot!(
        "reward_on_observation",
        err(
            &base_with(
                "reward (huc (yes (1.0)) (no (0.0)))",
                "reward (o (a (1.0)) (b (0.0)))"
            ),
            ErrorKind::RewardOnObservation
        )
    );
    let via_dd = base_with(
        "action go",
        "dd r (huc (yes (o' (a (1.0)))))\nenddd\naction go",
    )
    .replace(
        "reward (huc (yes (1.0)) (no (0.0)))",
        "reward [+ (1.0) (r)]",
    );
    insta::assert_snapshot!(
        "reward_on_observation_via_dd",
        err(&via_dd, ErrorKind::RewardOnObservation)
    );
    let cost = base_with("endaction", "    cost (oa)\nendaction");
    insta::assert_snapshot!(
        "cost_on_observation_indicator",
        err(&cost, ErrorKind::RewardOnObservation)
    );
}

#[test]
fn e_negative_probability() {
    insta::assert_snapshot!(
        "negative_probability_vector",
        err(
            &base_with("(office (0.1 0.9))", "(office (-0.1 1.1))"),
            ErrorKind::NegativeProbability
        )
    );
    let sp = base_with(
        "    l (l (office (0.1 0.9)) (shop (0.9 0.1)))",
        "    l (l' (office (-0.5)) (shop (1.5)))",
    );
    insta::assert_snapshot!(
        "negative_probability_const",
        err(&sp, ErrorKind::NegativeProbability)
    );
    // Arithmetic under operators is fine.
    ok(&base_with(
        "    l (l (office (0.1 0.9)) (shop (0.9 0.1)))",
        "    l [+ (1.0) [* (-1.0) (SAMEl)]]",
    ));
}

#[test]
fn e_truncated() {
    let cut = &BASE[..BASE.find("(no (0.0 1.0)))").unwrap() + 6];
    insta::assert_snapshot!("truncated_in_dd", err(cut, ErrorKind::Truncated));
    let cut = &BASE[..BASE.find("endaction").unwrap()];
    insta::assert_snapshot!("truncated_action", err(cut, ErrorKind::Truncated));
    err("(variables (a x y)", ErrorKind::Truncated);
    err("(variables (a x y))\ndd", ErrorKind::Truncated);
}

#[test]
fn e_unbalanced_bracket() {
    insta::assert_snapshot!(
        "unbalanced_bracket_mismatch",
        err(
            &base_with(
                "reward (huc (yes (1.0)) (no (0.0)))",
                "reward [+ (huc (yes (1.0)) (no (0.0))))"
            ),
            ErrorKind::UnbalancedBracket
        )
    );
    insta::assert_snapshot!(
        "unbalanced_bracket_stray",
        err(
            &base_with("discount 0.9", ")\ndiscount 0.9"),
            ErrorKind::UnbalancedBracket
        )
    );
}

#[test]
fn e_unexpected_token() {
    insta::assert_snapshot!(
        "unexpected_token",
        err(
            &base_with("reward (huc (yes (1.0))", "reward (huc yes (1.0)"),
            ErrorKind::UnexpectedToken
        )
    );
    insta::assert_snapshot!(
        "unexpected_keyword_in_action",
        err(&base_with("endaction\n", ""), ErrorKind::UnexpectedToken)
    );
    err(
        &base_with("discount 0.9", "discount yes"),
        ErrorKind::UnexpectedToken,
    );
    err("variables (a x y)", ErrorKind::UnexpectedToken);
}

#[test]
fn e_bad_number() {
    insta::assert_snapshot!(
        "bad_number",
        err(
            &base_with("discount 0.9", "discount 0.9.1"),
            ErrorKind::BadNumber
        )
    );
    err(&base_with("(1.0 0.0)", "(1.0 0.0e)"), ErrorKind::BadNumber);
    err(
        &base_with("discount 0.9", "discount 0.9\nhorizon 4.5"),
        ErrorKind::BadNumber,
    );
    err(
        &base_with("discount 0.9", "discount 0.9\ntolerance 1e"),
        ErrorKind::BadNumber,
    );
    // A literal that overflows to infinity is refused where it is written.
    let e = err(&base_with("(1.0 0.0)", "(1e400 0.0)"), ErrorKind::BadNumber);
    assert!(e.contains("`1e400` is out of range"), "{e}");
    err(
        &base_with("discount 0.9", "discount -2e308"),
        ErrorKind::BadNumber,
    );
}

#[test]
fn e_vector_length() {
    insta::assert_snapshot!(
        "vector_length",
        err(
            &base_with("(yes (1.0 0.0))", "(yes (1.0 0.0 0.0))"),
            ErrorKind::VectorLength
        )
    );
}

#[test]
fn e_vector_outside_cpt() {
    insta::assert_snapshot!(
        "vector_outside_cpt",
        err(
            &base_with("reward (huc (yes (1.0))", "reward (huc (yes (1.0 2.0))"),
            ErrorKind::VectorOutsideCpt
        )
    );
}

#[test]
fn e_not_normalized_vector() {
    insta::assert_snapshot!(
        "not_normalized_vector",
        err(
            &base_with("(office (0.1 0.9))", "(office (0.2 0.9))"),
            ErrorKind::NotNormalized
        )
    );
    // With `unnormalized` before the action, vectors need not sum to 1.
    let m = ok(&base_with("(office (0.1 0.9))", "(office (2 18))")
        .replace("action go", "unnormalised\naction go"));
    assert!(m.actions[0].unnormalized);
}

#[test]
fn e_too_deep() {
    let depth = parser::MAX_DEPTH + 10;
    let mut dd = String::new();
    for _ in 0..depth {
        dd.push_str("[+ ");
    }
    dd.push_str("(1.0)");
    for _ in 0..depth {
        dd.push(']');
    }
    let text = base_with(
        "reward (huc (yes (1.0)) (no (0.0)))",
        &format!("reward {dd}"),
    );
    let e = parse_str("deep.dat", text.as_bytes()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::TooDeep);
    // Just below the limit is fine.
    let depth = parser::MAX_DEPTH - 1;
    let mut dd = String::new();
    for _ in 0..depth {
        dd.push_str("[+ ");
    }
    dd.push_str("(1.0)");
    for _ in 0..depth {
        dd.push(']');
    }
    ok(&base_with(
        "reward (huc (yes (1.0)) (no (0.0)))",
        &format!("reward {dd}"),
    ));
}

#[test]
fn e_too_deep_snapshot() {
    let mut dd = String::new();
    for _ in 0..parser::MAX_DEPTH + 5 {
        dd.push_str("[*");
    }
    let text = base_with(
        "reward (huc (yes (1.0)) (no (0.0)))",
        &format!("reward\n{dd}"),
    );
    insta::assert_snapshot!(
        "too_deep",
        err(&text, ErrorKind::TooDeep).replace(&dd, "[*[*...")
    );
}

#[test]
fn e_invalid_character() {
    insta::assert_snapshot!(
        "invalid_character",
        err(
            &base_with("discount 0.9", "discount 0.9;"),
            ErrorKind::InvalidCharacter
        )
    );
    let mut bytes = base_with("discount 0.9", "discount 0.9 X").into_bytes();
    let x = bytes.iter().position(|&b| b == b'X').unwrap();
    bytes[x] = 0xFF;
    let e = parse_str("test.dat", &bytes).unwrap_err();
    assert_eq!(e.kind, ErrorKind::InvalidCharacter);
    insta::assert_snapshot!("invalid_utf8", e.render());
    // Non-UTF-8 inside a comment is fine.
    let mut bytes = base_with("discount 0.9", "discount 0.9 // X").into_bytes();
    let x = bytes.iter().rposition(|&b| b == b'X').unwrap();
    bytes[x] = 0xFF;
    parse_str("test.dat", &bytes).unwrap();
}

#[test]
fn e_io() {
    let e = parse_file(std::path::Path::new("/nonexistent/dir/model.dat")).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Io);
    assert_eq!(e.line, 1);
    assert!(e.render().contains("cannot read file"));
}

// ---------------------------------------------------------------- warnings

#[test]
fn w_omitted_values_spudd_dialect() {
    let m = ok(&base_with(
        "reward (huc (yes (1.0)) (no (0.0)))",
        "reward (huc (yes (1.0)))",
    ));
    assert_eq!(m.warnings.len(), 1);
    assert_eq!(m.warnings[0].kind, ErrorKind::OmittedValues);
    assert_eq!(m.warnings[0].severity, Severity::Warning);
    insta::assert_snapshot!("omitted_values_warning", m.warnings[0].render());
}

#[test]
fn w_no_omitted_values_warning_in_sp_dialect() {
    let text = "(variables (a x y z))\naction go a (a' (x (1.0))) endaction\nreward (a (y (1.0)))\ndiscount 0.9\n";
    let m = ok(text);
    assert!(m.warnings.is_empty());
    assert!(!m.spudd_dialect);
}

#[test]
fn w_predefined_collision() {
    let text = "(variables (a bc d) (ab c e))\naction go a (SAMEa) ab (SAMEab) endaction\nreward (abc)\ndiscount 0.9\n";
    let m = ok(text);
    assert_eq!(m.warnings.len(), 1);
    assert_eq!(m.warnings[0].kind, ErrorKind::PredefinedCollision);
    insta::assert_snapshot!("predefined_collision_warning", m.warnings[0].render());
    // The first declared variable wins.
    assert!(matches!(
        m.reward.unwrap().kind,
        ExprKind::Indicator {
            var: VarRef {
                index: 0,
                primed: true,
                ..
            },
            value: 0
        }
    ));
}

#[test]
fn w_predefined_shadowed() {
    let text = "(variables (a x y))\ndd ax (0.5) enddd\naction go a (SAMEa) endaction\nreward (ax)\ndiscount 0.9\n";
    let m = ok(text);
    assert_eq!(m.warnings.len(), 1);
    assert_eq!(m.warnings[0].kind, ErrorKind::PredefinedShadowed);
    insta::assert_snapshot!("predefined_shadowed_warning", m.warnings[0].render());
    assert_eq!(m.reward.unwrap().kind, ExprKind::Named(0));
}

// ---------------------------------------------------------------- lexing

fn kinds(text: &str) -> Vec<TokenKind> {
    let src = Source {
        file: "t",
        text: text.as_bytes(),
    };
    let mut i = Interner::new();
    lex(&src, &mut i)
        .unwrap()
        .into_iter()
        .map(|t| t.kind)
        .collect()
}

#[test]
fn lex_numbers() {
    let k = kinds("1e-5 2.5E3 .5 -3 +4 -.25 7. 1e+2");
    let nums: Vec<f64> = k
        .iter()
        .filter_map(|k| {
            if let TokenKind::Number(v) = k {
                Some(*v)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(nums, vec![1e-5, 2.5e3, 0.5, -3.0, 4.0, -0.25, 7.0, 100.0]);
    assert_eq!(kinds("1.2.3")[0], TokenKind::DigitWord);
    assert_eq!(kinds("2D")[0], TokenKind::DigitWord);
    assert_eq!(kinds("[- (1)")[1], TokenKind::Minus);
    assert_eq!(kinds("[+(1)")[1], TokenKind::Plus);
}

#[test]
fn lex_comments_and_whitespace() {
    // `/` alone starts a comment; CR, LF, tabs and other control bytes are whitespace.
    let k = kinds("a / comment ( ) \r\nb // another\r\n\x0c\tc\x01");
    assert_eq!(k.len(), 4);
    assert!(k
        .iter()
        .take(3)
        .all(|k| matches!(k, TokenKind::Name { primed: false, .. })));
}

#[test]
fn lex_primes() {
    let src = Source {
        file: "t",
        text: b"huc' huc ' a-b.c_d'",
    };
    let mut i = Interner::new();
    let t = lex(&src, &mut i).unwrap();
    assert!(matches!(t[0].kind, TokenKind::Name { primed: true, .. }));
    assert!(matches!(t[1].kind, TokenKind::Name { primed: false, .. }));
    assert_eq!(t[2].kind, TokenKind::Prime);
    match t[3].kind {
        TokenKind::Name { sym, primed } => {
            assert!(primed);
            assert_eq!(i.name(sym), "a-b.c_d");
        }
        _ => panic!(),
    }
}

#[test]
fn crlf_and_separate_prime_in_model() {
    let text = "(variables (huc yes no))\r\naction a\r\n  huc (huc (yes (huc ' (yes (1.0)))) (no (huc' (no (1.0)))))\r\nendaction\r\ndiscount 1e-1\r\n";
    let m = ok(text);
    assert_eq!(m.discount, 0.1);
    match &m.actions[0].cpts[0].kind {
        ExprKind::Node { var, children } => {
            assert!(!var.primed);
            match &children[0].1.kind {
                ExprKind::Node { var, .. } => assert!(var.primed),
                k => panic!("{k:?}"),
            }
        }
        k => panic!("{k:?}"),
    }
    // Errors on CRLF lines do not show the `\r`.
    let e = parse_str("t", text.replace("(no (huc'", "(nope (huc'").as_bytes()).unwrap_err();
    assert!(!e.source_line.contains('\r'));
    assert_eq!(e.line, 3);
}

// ---------------------------------------------------------------- constructs

#[test]
fn vector_leaves_resolve_to_nodes() {
    let m = ok(BASE);
    let cpt = &m.actions[0].cpts[1]; // l
    let ExprKind::Node { var, children } = &cpt.kind else {
        panic!()
    };
    assert_eq!(
        *var,
        VarRef {
            kind: VarKind::State,
            index: 1,
            primed: false
        }
    );
    let ExprKind::Node {
        var,
        children: leaf,
    } = &children[0].1.kind
    else {
        panic!()
    };
    assert_eq!(
        *var,
        VarRef {
            kind: VarKind::State,
            index: 1,
            primed: true
        }
    );
    assert_eq!(
        leaf.iter()
            .map(|(i, e)| (*i, e.as_const().unwrap()))
            .collect::<Vec<_>>(),
        vec![(0, 0.1), (1, 0.9)]
    );
    let obs = &m.actions[0].observe[0];
    let ExprKind::Node { var, .. } = &obs.kind else {
        panic!()
    };
    assert_eq!(
        *var,
        VarRef {
            kind: VarKind::Observation,
            index: 0,
            primed: true
        }
    );
}

#[test]
fn vector_inside_product_in_observe() {
    let text = base_with(
        "observe o (0.5 0.5) endobserve",
        "observe o [* (huc (yes (0.5 0.5)) (no (0.2 0.8))) (0.5 0.5)] endobserve",
    )
    .replace("action go", "unnormalized\naction go");
    let m = ok(&text);
    assert!(matches!(m.actions[0].observe[0].kind, ExprKind::Product(_)));
}

#[test]
fn belief_block() {
    let text = "(variables (a x y) (b p q r))\nbelief\n a (0.5 0.5)\n b (b (p (0.2)) (q (0.3)) (r (0.5)))\nendbelief\naction go a (SAMEa) b (SAMEb) endaction\ndiscount 0.9\n";
    let m = ok(text);
    let init = m.init.unwrap();
    let ExprKind::Product(f) = &init.kind else {
        panic!("{init:?}")
    };
    assert_eq!(f.len(), 2);
    let ExprKind::Node { var, .. } = &f[0].kind else {
        panic!()
    };
    assert_eq!(
        *var,
        VarRef {
            kind: VarKind::State,
            index: 0,
            primed: false
        }
    );
    err(
        &text.replace("(0.5 0.5)", "(0.5 0.25 0.25)"),
        ErrorKind::VectorLength,
    );
    err(
        &text.replace(" b (b", " a (b"),
        ErrorKind::DuplicateDefinition,
    );
    err(
        &(text.to_string() + "init (1.0)\n"),
        ErrorKind::DuplicateDefinition,
    );
}

#[test]
fn ir_action() {
    let text = base_with(
        "reward",
        "IRaction commit values (x1 x2 null)\n cost (x1 (huc (yes (-0.19)) (no (0.57)))\n x2 (0.5) null (-0.0))\nendaction\nreward",
    );
    let m = ok(&text);
    assert_eq!(m.ir_actions.len(), 1);
    let ir = &m.ir_actions[0];
    assert_eq!(ir.name, "commit");
    assert_eq!(ir.values, vec!["x1", "x2", "null"]);
    assert_eq!(ir.costs.len(), 3);
    assert_eq!(ir.costs[2].as_const(), Some(-0.0));
    err(
        &text.replace("null (-0.0)", "nul (-0.0)"),
        ErrorKind::UnknownValue,
    );
}

#[test]
fn numeric_action_cost() {
    let text = "(variables (a x y))\naction up 0.1\n a (a (x (1 0)) (y (0 1)))\nendaction\naction down 5\n a (SAMEa)\nendaction\ndiscount 0.9\n";
    let m = ok(text);
    assert_eq!(m.actions[0].numeric_cost, Some(0.1));
    assert_eq!(m.actions[1].numeric_cost, Some(5.0));
    assert!(m.spudd_dialect);
}

#[test]
fn numeric_value_names_and_odd_names() {
    let text = "(variables (xPos 0 1 2) (r-1.b g b))\naction move-1\n xPos (xPos (0 (xPos' (1 (1.0)))) (1 (xPos' (2 (1.0)))) (2 (xPos' (2 (1.0)))))\n r-1.b (SAMEr-1.b)\nendaction\nreward (xPos (2 (1.0)))\ndiscount .95\n";
    let m = ok(text);
    assert_eq!(m.state_vars[0].values, vec!["0", "1", "2"]);
    assert_eq!(m.state_vars[1].name, "r-1.b");
    assert_eq!(m.actions[0].name, "move-1");
    assert_eq!(m.discount, 0.95);
    let ExprKind::Node { children, .. } = &m.reward.unwrap().kind else {
        panic!()
    };
    assert_eq!(children[0].0, 2);
    // `(xPos2)` is the predefined indicator of xPos' = 2.
    let m = ok(&text.replace("reward (xPos (2 (1.0)))", "reward (xPos2)"));
    assert_eq!(
        m.reward.unwrap().kind,
        ExprKind::Indicator {
            var: VarRef {
                kind: VarKind::State,
                index: 0,
                primed: true
            },
            value: 2
        }
    );
}

#[test]
fn operators_named_dds_and_adjuncts() {
    let text = "(variables (a x y))\n(observations (o p q))\ndd t (a (x (a' (x (0.9)) (y (0.1)))) (y (a' (y (1.0))))) enddd\n\
        dd n [# a' [* (t) (0.5)]] enddd\n\
        dd s [! [- (t) (ax) (SAMEa)]] enddd\n\
        dd q [$ (1.0) (2.0)] enddd\n\
        action go a (n) observe o (o' (p (1.0))) endobserve cost (s) endaction\n\
        adjunct initgoal (a (x (1.0)))\ndiscount (0.9)\ntolerance 1e-3\n";
    let m = ok(text);
    assert_eq!(m.dds.len(), 4);
    assert!(matches!(
        m.dds[1].expr.kind,
        ExprKind::Normalize {
            var: VarRef { primed: true, .. },
            ..
        }
    ));
    let ExprKind::NormalizeState(inner) = &m.dds[2].expr.kind else {
        panic!()
    };
    let ExprKind::Difference(args) = &inner.kind else {
        panic!()
    };
    assert_eq!(args[0].kind, ExprKind::Named(0));
    assert!(matches!(args[1].kind, ExprKind::Indicator { .. }));
    assert_eq!(args[2].kind, ExprKind::Same(0));
    assert!(matches!(m.dds[3].expr.kind, ExprKind::Quotient(_)));
    assert_eq!(m.actions[0].cpts[0].kind, ExprKind::Named(1));
    assert_eq!(m.adjuncts[0].0, "initgoal");
    assert_eq!(m.discount, 0.9);
    assert!(m.discount_expr.is_some());
    assert_eq!(m.tolerance, Some(1e-3));
    assert!(m.init.is_none());
}

#[test]
fn dd_may_share_a_variable_name() {
    let text = "(variables (a x y))\ndd a (a (x (a' (x (1.0)))) (y (a' (y (1.0))))) enddd\naction go a (a) endaction\ndiscount 0.9\n";
    let m = ok(text);
    assert_eq!(m.actions[0].cpts[0].kind, ExprKind::Named(0));
}

#[test]
fn state_dependent_discount() {
    let m = ok(&base_with(
        "discount 0.9",
        "discount (huc (yes (0.75)) (no (1.0)))\nhorizon 47",
    ));
    assert_eq!(m.discount, 1.0);
    assert!(m.discount_expr.is_some());
}

#[test]
fn spans_point_into_source() {
    let m = ok(BASE);
    let a = &m.actions[0];
    assert_eq!(&BASE[a.span.start..a.span.end], "go");
    let r = m.reward.as_ref().unwrap();
    assert_eq!(
        &BASE[r.span.start..r.span.end],
        "(huc (yes (1.0)) (no (0.0)))"
    );
    assert_eq!(
        &BASE[m.spans.discount.start..m.spans.discount.end],
        "discount 0.9"
    );
    assert_eq!(
        &BASE[m.state_vars[1].span.start..m.state_vars[1].span.end],
        "(l office shop)"
    );
    let d = m.diagnostic(
        Severity::Error,
        ErrorKind::NotNormalized,
        a.cpts[0].span,
        "CPT does not sum to 1",
        "here",
    );
    assert_eq!(d.line, 4);
}

#[test]
fn unnormalized_flag_per_action() {
    let text = "(variables (a x y))\naction one a (SAMEa) endaction\nunnormalized\naction two a (SAMEa) endaction\ndiscount 0.9\n";
    let m = ok(text);
    assert!(!m.actions[0].unnormalized);
    assert!(m.actions[1].unnormalized);
}

#[test]
fn never_panics_on_garbage() {
    for text in [
        &b""[..],
        b"(",
        b")",
        b"[",
        b"'",
        b"(variables",
        b"(variables (",
        b"(variables (a",
        b"(variables (a x y)) action",
        b"(variables (a x y)) action b a",
        b"(variables (a x y)) action b a (",
        b"(variables (a x y)) action b a (a (x",
        b"(variables (a x y)) action b a [",
        b"(variables (a x y)) action b a [#",
        b"(variables (a x y)) IRaction",
        b"(variables (a x y)) IRaction i values (",
        b"(variables (a x y)) IRaction i values (p) cost (p",
        b"\xff\xfe",
        b"1e999999",
        b"discount 1e999",
    ] {
        let r = std::panic::catch_unwind(|| parse_str("g", text));
        let e = r.expect("panicked").unwrap_err();
        assert!(e.line >= 1);
    }
}
