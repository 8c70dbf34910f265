use super::*;
use crate::task::subtask::{Action, SubTaskError};

fn err(text: &str) -> TaskParseError {
    parse_task(text).expect_err("malformed input must fail")
}

#[test]
fn parses_the_example_task_in_order() {
    let tasks = parse_task("walk to sofa; sit on sofa; lie on bed; stand up; walk to 1.5 2.0")
        .expect("valid task");
    assert_eq!(
        tasks,
        vec![
            SubTask::walk_to_object("sofa"),
            SubTask::sit_on("sofa"),
            SubTask::lie_on("bed"),
            SubTask::stand_up(),
            SubTask::walk_to_point(1.5, 2.0),
        ]
    );
}

#[test]
fn accepts_optional_words_case_commas_user_newlines_comments_and_trailing_semicolons() {
    let text = "Walk To the Sofa_2;;\n  sit down on the chair.1 # a comment; not a task\n\
                lie down on bed;get up; walk to me; WALK TO user;walk to -0.5, +3e-1;;;\n\n";
    let tasks = parse_task(text).expect("valid task");
    assert_eq!(
        tasks,
        vec![
            SubTask::walk_to_object("Sofa_2"),
            SubTask::sit_on("chair.1"),
            SubTask::lie_on("bed"),
            SubTask::get_up(),
            SubTask::walk_to_user(),
            SubTask::walk_to_user(),
            SubTask::walk_to_point(-0.5, 0.3),
        ]
    );
}

#[test]
fn empty_input_is_an_error_at_the_end() {
    for text in ["", "   ", ";", "; ;", "# only a comment\n"] {
        let e = err(text);
        assert_eq!(e.expected, VERBS, "{text:?}");
        assert_eq!(e.found, "end of input", "{text:?}");
    }
    assert_eq!((err("   ").line, err("   ").column), (1, 4));
}

#[test]
fn empty_sub_task_before_another_is_an_error_at_its_semicolon() {
    let e = err("walk to sofa;; sit on sofa");
    assert_eq!((e.line, e.column), (1, 14));
    assert!(e.to_string().contains("a sub-task before ';'"), "{e}");
    let e = err("; walk to sofa");
    assert_eq!((e.line, e.column), (1, 1));
}

#[test]
fn unknown_verb_names_the_word_and_its_column() {
    let e = err("walk to sofa; jump on bed");
    assert_eq!((e.line, e.column), (1, 15));
    assert_eq!(e.found, "'jump'");
    assert_eq!(
        e.to_string(),
        "line 1, column 15: expected a verb (walk, sit, lie, stand, get), found 'jump'"
    );
}

#[test]
fn missing_targets_and_keywords_point_past_the_sub_task() {
    let e = err("walk to");
    assert_eq!(
        (e.column, e.expected, e.found.as_str()),
        (8, TARGET, "end of sub-task")
    );
    let e = err("sit on sofa; lie on ; stand up");
    assert_eq!((e.column, e.expected), (21, OBJECT));
    let e = err("walk sofa");
    assert_eq!(
        (e.column, e.expected, e.found.as_str()),
        (6, "'to' after 'walk'", "'sofa'")
    );
    let e = err("stand");
    assert_eq!((e.column, e.expected), (6, "'up' after 'stand'"));
    let e = err("get down");
    assert_eq!((e.column, e.expected), (5, "'up' after 'get'"));
    let e = err("sit sofa");
    assert_eq!(e.expected, "'on' after 'sit'");
}

#[test]
fn bad_numbers_are_errors_at_the_number() {
    let e = err("walk to 1.5 2.x");
    assert_eq!(
        (e.column, e.expected, e.found.as_str()),
        (13, NUMBER, "'2.x'")
    );
    let e = err("walk to 1.5");
    assert_eq!((e.column, e.expected), (12, Y));
    let e = err("walk to 1e999 0");
    assert_eq!((e.column, e.expected), (9, NUMBER));
    let e = err("walk to -abc 1");
    assert_eq!(e.found, "'-abc'");
}

#[test]
fn sit_and_lie_need_objects_and_extra_words_are_errors() {
    assert_eq!(err("sit on 1 2").found, "'1'");
    assert_eq!(err("lie on user").expected, OBJECT);
    let e = err("stand up now");
    assert_eq!((e.column, e.expected, e.found.as_str()), (10, END, "'now'"));
    let e = err("walk to sofa, sit on sofa");
    assert_eq!((e.column, e.found.as_str()), (13, "','"));
    assert_eq!(err("walk to (sofa)").expected, TARGET);
}

#[test]
fn errors_report_lines_and_character_columns() {
    let e = err("walk to sofa\nsit on canapé\n  lie on ;");
    assert_eq!((e.line, e.column, e.expected), (3, 10, OBJECT));
    // Columns count characters, not bytes: 'é' is one column.
    let e = err("walk to canapé x");
    assert_eq!((e.line, e.column), (1, 16));
}

#[test]
fn formatting_round_trips_through_the_parser() {
    let tasks = vec![
        SubTask::walk_to_object("sofa"),
        SubTask::sit_on("sofa"),
        SubTask::stand_up(),
        SubTask::walk_to_point(1.0 / 3.0, -2.0),
        SubTask::walk_to_user(),
        SubTask::lie_on("bed"),
        SubTask::get_up(),
    ];
    let text = format_task(&tasks);
    assert!(text.starts_with("walk to sofa; sit on sofa; stand up; walk to 0.33333334 -2.0"));
    assert_eq!(parse_task(&text).expect("round trip"), tasks);
}

#[test]
fn checked_constructor_rejects_targets_that_do_not_fit() {
    assert_eq!(
        SubTask::new(Action::Sit, None),
        Err(SubTaskError::MissingTarget(Action::Sit))
    );
    assert!(matches!(
        SubTask::new(Action::Lie, Some(Target::Point(0.0, 0.0))),
        Err(SubTaskError::NeedsObject(Action::Lie, _))
    ));
    assert_eq!(
        SubTask::new(Action::GetUp, Some(Target::User)),
        Err(SubTaskError::UnexpectedTarget(Action::GetUp))
    );
    assert!(matches!(
        SubTask::new(Action::Walk, Some(Target::Point(f32::NAN, 0.0))),
        Err(SubTaskError::NonFinitePoint(..))
    ));
    assert_eq!(
        SubTask::new(Action::Walk, Some(Target::User)),
        Ok(SubTask::walk_to_user())
    );
    let e = SubTask::new(Action::Sit, Some(Target::User)).expect_err("needs object");
    assert_eq!(e.to_string(), "'sit on' needs an object, not user");
}

#[test]
fn task_file_errors_name_the_file_and_line() {
    let dir = std::env::temp_dir().join(format!("dip-task-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let good = dir.join("good.task");
    std::fs::write(&good, "# demo\nwalk to sofa\nsit on sofa;\n").expect("write");
    assert_eq!(
        parse_task_file(&good).expect("valid file"),
        vec![SubTask::walk_to_object("sofa"), SubTask::sit_on("sofa")]
    );
    let bad = dir.join("bad.task");
    std::fs::write(&bad, "walk to sofa\nfly to moon\n").expect("write");
    let msg = parse_task_file(&bad).expect_err("bad verb").to_string();
    assert!(
        msg.contains("bad.task") && msg.contains("line 2, column 1"),
        "{msg}"
    );
    let missing = dir.join("missing.task");
    let msg = parse_task_file(&missing).expect_err("no file").to_string();
    assert!(msg.contains("missing.task"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}
