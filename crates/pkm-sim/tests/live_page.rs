//! The live page: one HTML document whose header holds the title and the robot's scene (the
//! replay's), markup in the title kept as text, and the bundled script that cannot end its
//! element early.

use pkm_model::RobotDescription;
use pkm_sim::live_page::{live_page_html, LIVE_JS};
use serde_json::Value;

fn header(html: &str) -> Value {
    let start = html
        .find("<script type=\"application/json\" id=\"pkm-live-header\">")
        .unwrap();
    let rest = &html[start..];
    let open = rest.find('>').unwrap() + 1;
    let close = rest.find("</script>").unwrap();
    serde_json::from_str(&rest[open..close]).unwrap()
}

#[test]
fn the_page_carries_the_scene_and_keeps_markup_as_text() {
    let evil = "<img src=x onerror=alert(1)> & </script>";
    for (robot, legs) in [(RobotDescription::veloce(), 4), (RobotDescription::delta(), 3)] {
        let html = live_page_html(evil, &robot).unwrap();
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert!(!html.contains("<img"), "markup in the title reached the page as markup");
        assert_eq!(html.matches("</script>").count(), 2, "the header and the script only");
        let h = header(&html);
        assert_eq!(h["format"], "pkm-live");
        assert_eq!(h["title"], evil, "the title, as text, in the header");
        assert_eq!(h["scene"]["legs"].as_array().unwrap().len(), legs);
        assert!(html.contains("<div id=\"pkm-live\">"));
        assert!(html.len() > LIVE_JS.len());
    }
}
